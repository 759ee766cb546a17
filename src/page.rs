//! `report.html`: the run on one self-contained page (inline PNG and SVG,
//! no scripts, no network) beside `report.json`: the mesh rendered from
//! three viewpoints fitted to its bounds, the trajectory from above
//! (coloured by its error against the dataset's poses where they exist),
//! the fragment graph (odometry, and every verified pair by modality and
//! by what became of it), the time per stage, and the measured figures.
//!
//! Cost: the renders rasterise the mesh's triangles once per view
//! (O(triangles + pixels)); the rest is linear in frames and pairs.

use crate::report::StageTime;
use crate::stages::evaluate::Metrics;
use matchfuse::error::Result;
use matchfuse::geometry::pose::look_at;
use matchfuse::geometry::Pose;
use matchfuse::io::ply::Mesh;
use matchfuse::mapping::BaSection;
use matchfuse::registration::fragment_pairs::{Kept, PairRecord};
use nalgebra::{Point3, Vector3};
use std::fmt::Write as _;

/// What the page shows.
pub struct PageInput<'a> {
    pub title: &'a str,
    pub summary: &'a str,
    pub mesh: &'a Mesh,
    /// The frames' final world_from_camera, and the dataset's (aligned to
    /// ours) where it has them.
    pub poses: &'a [Pose],
    pub truth: Option<&'a [Pose]>,
    pub fragment_poses: &'a [Pose],
    pub records: &'a [PairRecord],
    pub ba: &'a BaSection,
    /// Verified pairs more than 20 cm from the dataset's relative pose.
    pub wrong: &'a [[usize; 2]],
    pub stages: &'a [StageTime],
    pub metrics: &'a Metrics,
    pub up: Vector3<f64>,
}

const W: usize = 420;
const H: usize = 315;

/// One run's page in pieces (the compare page lays several side by side).
#[derive(Debug, Clone, Default)]
pub struct PageParts {
    pub title: String,
    pub summary: String,
    /// The mesh views (`<figure>`s).
    pub views: String,
    pub trajectory: String,
    pub graph: String,
    pub stages: String,
    pub figures: String,
}

fn esc(t: &str) -> String {
    t.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;")
}

const STYLE: &str = "body{font-family:sans-serif;margin:1.5em;color:#222;max-width:1400px}h1{font-size:1.4em}h2{font-size:1.1em;margin-top:1.5em}\
     .row{display:flex;flex-wrap:wrap;gap:12px}.col{flex:1;min-width:420px}figure{margin:0}figcaption{font-size:.85em;color:#555}\
     table{border-collapse:collapse}td,th{border:1px solid #ccc;padding:3px 8px;text-align:right}th{background:#f4f4f4}\
     .summary{font-family:monospace;font-size:.85em;background:#f8f8f8;padding:.6em;white-space:pre-wrap}";

fn head(title: &str) -> String {
    format!("<!DOCTYPE html><html lang=\"en\"><head><meta charset=\"utf-8\"><title>{} — matchfuse</title><style>{STYLE}</style></head><body>", esc(title))
}

/// The pieces of one run's page.
pub fn parts(p: &PageInput) -> Result<PageParts> {
    let mut views = String::new();
    for (name, img) in mesh_views(p.mesh, p.up)? {
        let _ = write!(
            views,
            "<figure><img alt=\"mesh, {name}\" width=\"{W}\" height=\"{H}\" src=\"data:image/png;base64,{}\"><figcaption>{name}</figcaption></figure>",
            base64(&img)
        );
    }
    Ok(PageParts {
        title: p.title.to_string(),
        summary: p.summary.to_string(),
        views,
        trajectory: trajectory_svg(p),
        graph: graph_svg(p),
        stages: stages_svg(p.stages),
        figures: figures_table(p.metrics),
    })
}

/// One run's page.
pub fn page(p: &PageParts) -> String {
    let mut s = head(&p.title);
    let _ = write!(s, "<h1>{}</h1><p class=\"summary\">{}</p>", esc(&p.title), esc(&p.summary));
    let _ = write!(s, "<h2>Mesh</h2><div class=\"row\">{}</div>", p.views);
    let _ = write!(
        s,
        "<h2>Trajectory and fragment graph (from above)</h2><div class=\"row\">{}{}</div>",
        p.trajectory, p.graph
    );
    let _ = writeln!(
        s,
        "<h2>Time per stage</h2>{}<p><small>A stage whose inputs were unchanged was read from the cache and takes no time.</small></p><h2>Figures</h2>{}</body></html>",
        p.stages, p.figures
    );
    s
}

/// `compare`'s page: the runs of one scene side by side, a column each.
pub fn compare_page(title: &str, runs: &[PageParts]) -> String {
    let mut s = head(title);
    let _ = write!(s, "<h1>{}</h1>", esc(title));
    let section = |s: &mut String, name: &str, f: &dyn Fn(&PageParts) -> String| {
        let _ = write!(s, "<h2>{name}</h2><div class=\"row\">");
        for r in runs {
            let _ = write!(s, "<div class=\"col\"><h3>{}</h3>{}</div>", esc(&r.title), f(r));
        }
        s.push_str("</div>");
    };
    section(&mut s, "Figures", &|r| format!("{}<p class=\"summary\">{}</p>", r.figures, esc(&r.summary)));
    section(&mut s, "Mesh", &|r| r.views.clone());
    section(&mut s, "Fragment graph", &|r| r.graph.clone());
    section(&mut s, "Trajectory", &|r| r.trajectory.clone());
    section(&mut s, "Time per stage", &|r| r.stages.clone());
    s.push_str("</body></html>\n");
    s
}

/// Projection of world points onto the plane perpendicular to `up`:
/// two orthonormal axes.
fn plane_axes(up: Vector3<f64>) -> (Vector3<f64>, Vector3<f64>) {
    let a = if up.cross(&Vector3::x()).norm() > 0.5 { up.cross(&Vector3::x()) } else { up.cross(&Vector3::y()) };
    let a = a.normalize();
    (a, up.cross(&a).normalize())
}

/// Fit 2-D points into a `w`×`h` box with a margin: a function mapping to pixels.
fn fit(points: &[(f64, f64)], w: f64, h: f64) -> impl Fn((f64, f64)) -> (f64, f64) {
    let (mut lo, mut hi) = ((f64::MAX, f64::MAX), (f64::MIN, f64::MIN));
    for &(x, y) in points {
        lo = (lo.0.min(x), lo.1.min(y));
        hi = (hi.0.max(x), hi.1.max(y));
    }
    let span = (hi.0 - lo.0).max(hi.1 - lo.1).max(1e-6);
    let scale = (w.min(h) - 40.0) / span;
    let (cx, cy) = ((lo.0 + hi.0) / 2.0, (lo.1 + hi.1) / 2.0);
    move |(x, y)| (w / 2.0 + (x - cx) * scale, h / 2.0 - (y - cy) * scale)
}

fn trajectory_svg(p: &PageInput) -> String {
    let (a, b) = plane_axes(p.up);
    let flat = |q: &Pose| (q.translation.vector.dot(&a), q.translation.vector.dot(&b));
    let ours: Vec<(f64, f64)> = p.poses.iter().map(flat).collect();
    let truth: Vec<(f64, f64)> = p.truth.map(|t| t.iter().map(flat).collect()).unwrap_or_default();
    let all: Vec<(f64, f64)> = ours.iter().chain(&truth).copied().collect();
    let (w, h) = (520.0, 420.0);
    let to = fit(&all, w, h);
    let mut s = format!("<figure><svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{w}\" height=\"{h}\" style=\"background:#fff;border:1px solid #ddd\">");
    if !truth.is_empty() {
        let pts: Vec<String> = truth.iter().map(|&q| to(q)).map(|(x, y)| format!("{x:.1},{y:.1}")).collect();
        let _ = write!(
            s,
            "<polyline fill=\"none\" stroke=\"#999\" stroke-width=\"1\" stroke-dasharray=\"3,2\" points=\"{}\"/>",
            pts.join(" ")
        );
    }
    // Ours, each segment coloured by its end's distance to the dataset's pose (blue 0 → red ≥ 5 cm).
    let err: Vec<f64> = match p.truth {
        Some(t) => p.poses.iter().zip(t).map(|(o, g)| (o.translation.vector - g.translation.vector).norm()).collect(),
        None => vec![0.0; p.poses.len()],
    };
    for k in 1..ours.len() {
        let (x0, y0) = to(ours[k - 1]);
        let (x1, y1) = to(ours[k]);
        let f = (err[k] / 0.05).clamp(0.0, 1.0);
        let colour = format!("rgb({},{},{})", (40.0 + 215.0 * f) as u8, 60, (230.0 - 200.0 * f) as u8);
        let _ = write!(s, "<line x1=\"{x0:.1}\" y1=\"{y0:.1}\" x2=\"{x1:.1}\" y2=\"{y1:.1}\" stroke=\"{colour}\" stroke-width=\"2\"/>");
    }
    s.push_str("</svg><figcaption>camera path from above: ours coloured by distance to the dataset's pose (blue 0, red ≥ 5 cm), the dataset's dashed grey");
    if p.truth.is_none() {
        s.push_str(" (this dataset has no poses)");
    }
    s.push_str("</figcaption></figure>");
    s
}

fn graph_svg(p: &PageInput) -> String {
    let (a, b) = plane_axes(p.up);
    let centres: Vec<(f64, f64)> =
        p.fragment_poses.iter().map(|q| (q.translation.vector.dot(&a), q.translation.vector.dot(&b))).collect();
    let (w, h) = (520.0, 420.0);
    let to = fit(&centres, w, h);
    let mut s = format!("<figure><svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{w}\" height=\"{h}\" style=\"background:#fff;border:1px solid #ddd\">");
    let (rejected, switched) = (p.ba.rejected(), p.ba.switched_off());
    let line = |s: &mut String, i: usize, j: usize, colour: &str, dash: &str, width: f64| {
        let ((x0, y0), (x1, y1)) = (to(centres[i]), to(centres[j]));
        let _ = write!(s, "<line x1=\"{x0:.1}\" y1=\"{y0:.1}\" x2=\"{x1:.1}\" y2=\"{y1:.1}\" stroke=\"{colour}\" stroke-width=\"{width}\" stroke-dasharray=\"{dash}\"/>");
    };
    for k in 1..centres.len() {
        line(&mut s, k - 1, k, "#bbb", "", 4.0);
    }
    for r in p.records.iter().filter(|r| r.verified && r.a < centres.len() && r.b < centres.len()) {
        let e = [r.a, r.b];
        let colour = if p.wrong.contains(&e) {
            "#000"
        } else if p.ba.depth_contradicted.contains(&e) {
            "#8e44ad"
        } else if switched.contains(&e) {
            "#e67e22"
        } else if rejected.contains(&e) {
            "#c0392b"
        } else {
            "#27ae60"
        };
        let dash = match r.kept {
            Kept::Colour => "6,3",
            Kept::Geometry => "",
            _ => "1,0",
        };
        line(&mut s, r.a, r.b, colour, dash, if matches!(r.kept, Kept::Both) { 2.5 } else { 1.5 });
    }
    for (k, &c) in centres.iter().enumerate() {
        let (x, y) = to(c);
        let _ = write!(s, "<circle cx=\"{x:.1}\" cy=\"{y:.1}\" r=\"9\" fill=\"#fff\" stroke=\"#333\"/><text x=\"{x:.1}\" y=\"{:.1}\" font-size=\"10\" text-anchor=\"middle\">{k}</text>", y + 3.5);
    }
    s.push_str("</svg><figcaption>fragments at their positions: odometry grey; verified pairs kept green, switched off by the line process orange, rejected by BA red, left out by the depth check purple, wrong against the dataset's poses black; geometry solid, colour dashed, both thick</figcaption></figure>");
    s
}

fn stages_svg(stages: &[StageTime]) -> String {
    let total: f64 = stages.iter().map(|t| t.seconds).sum::<f64>().max(1e-9);
    let (w, row) = (700.0, 20.0);
    let mut s = format!(
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{w}\" height=\"{}\">",
        row * stages.len() as f64 + 4.0
    );
    for (n, t) in stages.iter().enumerate() {
        let y = n as f64 * row;
        let bar = (w - 260.0) * t.seconds / total;
        let _ = write!(
            s,
            "<text x=\"0\" y=\"{:.1}\" font-size=\"12\">{}</text><rect x=\"110\" y=\"{:.1}\" width=\"{bar:.1}\" height=\"{:.1}\" fill=\"#4a78b5\"/><text x=\"{:.1}\" y=\"{:.1}\" font-size=\"12\">{:.1} s</text>",
            y + 14.0,
            t.name,
            y + 3.0,
            row - 6.0,
            116.0 + bar,
            y + 14.0,
            t.seconds
        );
    }
    s.push_str("</svg>");
    s
}

fn figures_table(m: &Metrics) -> String {
    let cm = |v: Option<f64>| v.map_or("n/a".to_string(), |x| format!("{:.2} cm", 100.0 * x));
    let pct = |v: Option<f64>| v.map_or("n/a".to_string(), |x| format!("{:.1} %", 100.0 * x));
    let rows = [
        ("ATE RMSE", cm(m.ate_rmse_m)),
        ("RPE", cm(m.rpe_trans_m)),
        ("mesh accuracy (median)", cm(m.mesh_accuracy_median_m)),
        ("mesh completeness", pct(m.mesh_completeness)),
        ("pairs registered / candidates", format!("{} / {}", m.registered_pairs, m.candidate_pairs)),
        ("loop-closure recall", pct(m.registration_recall)),
        ("depth agreement across fragments (ours)", pct(m.depth_agreement)),
        ("depth agreement, the dataset's poses", pct(m.depth_agreement_given)),
        ("wall time", format!("{:.1} s", m.seconds)),
    ];
    let mut s = String::from("<table><tr><th>figure</th><th>value</th></tr>");
    for (k, v) in rows {
        let _ = write!(s, "<tr><td style=\"text-align:left\">{k}</td><td>{v}</td></tr>");
    }
    s.push_str("</table>");
    s
}

/// The mesh from above, from a corner and from the side, fitted to its
/// robust bounds, flat-shaded by triangle normal: PNG bytes per view.
fn mesh_views(mesh: &Mesh, up: Vector3<f64>) -> Result<Vec<(&'static str, Vec<u8>)>> {
    let Some((lo, hi)) = matchfuse::fusion::bounds(mesh) else { return Ok(Vec::new()) };
    let c = (lo + hi) / 2.0;
    let ext = (hi - lo).norm().max(0.1);
    let (side, fwd) = plane_axes(up);
    let views = [
        ("from above", look_at(c + up * ext * 1.1 + side * 1e-3 * ext, c, fwd)),
        ("from a corner", look_at(c + (side + fwd).normalize() * ext * 0.7 + up * ext * 0.45, c, up)),
        ("from the side", look_at(c - fwd * ext * 0.8 + up * ext * 0.15, c, up)),
    ];
    let mut out = Vec::new();
    for (name, pose) in views {
        let img = rasterise(mesh, &pose, ext);
        out.push((name, matchfuse::io::images::encode_png_rgb(W as u32, H as u32, &img)?));
    }
    Ok(out)
}

/// Z-buffered flat shading of the mesh's triangles seen from `pose`
/// (world_from_camera, looking along +z), focal length fitted to `ext`.
fn rasterise(mesh: &Mesh, pose: &Pose, ext: f64) -> Vec<u8> {
    let inv = pose.inverse();
    let f = 0.9 * W as f64;
    let (cx, cy) = (W as f64 / 2.0, H as f64 / 2.0);
    let cam: Vec<Vector3<f64>> =
        mesh.vertices.iter().map(|v| (inv * Point3::new(v[0] as f64, v[1] as f64, v[2] as f64)).coords).collect();
    let mut depth = vec![f64::INFINITY; W * H];
    let mut img = vec![255u8; W * H * 3];
    let light = Vector3::new(-0.3, -0.5, -1.0).normalize();
    let near = 0.02 * ext;
    for t in &mesh.triangles {
        let [a, b, c] = [cam[t[0] as usize], cam[t[1] as usize], cam[t[2] as usize]];
        if a.z < near || b.z < near || c.z < near {
            continue;
        }
        let n = (b - a).cross(&(c - a));
        if n.norm() == 0.0 {
            continue;
        }
        let n = n.normalize();
        let shade = 0.25 + 0.75 * n.dot(&light).abs();
        let base = if mesh.colors.len() == mesh.vertices.len() {
            let k = t[0] as usize;
            [mesh.colors[k][0] as f64, mesh.colors[k][1] as f64, mesh.colors[k][2] as f64]
        } else {
            [200.0, 200.0, 200.0]
        };
        let px = |v: &Vector3<f64>| (cx + f * v.x / v.z, cy + f * v.y / v.z);
        let (p0, p1, p2) = (px(&a), px(&b), px(&c));
        let area = (p1.0 - p0.0) * (p2.1 - p0.1) - (p1.1 - p0.1) * (p2.0 - p0.0);
        if area.abs() < 1e-12 {
            continue;
        }
        let x0 = p0.0.min(p1.0).min(p2.0).floor().max(0.0) as usize;
        let x1 = (p0.0.max(p1.0).max(p2.0).ceil() as isize).min(W as isize - 1);
        let y0 = p0.1.min(p1.1).min(p2.1).floor().max(0.0) as usize;
        let y1 = (p0.1.max(p1.1).max(p2.1).ceil() as isize).min(H as isize - 1);
        if x1 < 0 || y1 < 0 {
            continue;
        }
        for y in y0..=y1 as usize {
            for x in x0..=x1 as usize {
                let (qx, qy) = (x as f64 + 0.5, y as f64 + 0.5);
                let w0 = ((p1.0 - qx) * (p2.1 - qy) - (p1.1 - qy) * (p2.0 - qx)) / area;
                let w1 = ((p2.0 - qx) * (p0.1 - qy) - (p2.1 - qy) * (p0.0 - qx)) / area;
                let w2 = 1.0 - w0 - w1;
                if w0 < 0.0 || w1 < 0.0 || w2 < 0.0 {
                    continue;
                }
                let z = w0 * a.z + w1 * b.z + w2 * c.z;
                let i = y * W + x;
                if z < depth[i] {
                    depth[i] = z;
                    for ch in 0..3 {
                        img[3 * i + ch] = (base[ch] * shade).clamp(0.0, 255.0) as u8;
                    }
                }
            }
        }
    }
    img
}

/// Standard base64 of `bytes`.
fn base64(bytes: &[u8]) -> String {
    const A: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut s = String::with_capacity(bytes.len().div_ceil(3) * 4);
    for c in bytes.chunks(3) {
        let n = (c[0] as u32) << 16 | (*c.get(1).unwrap_or(&0) as u32) << 8 | *c.get(2).unwrap_or(&0) as u32;
        for k in 0..4 {
            if k <= c.len() {
                s.push(A[(n >> (18 - 6 * k) & 63) as usize] as char);
            } else {
                s.push('=');
            }
        }
    }
    s
}

#[cfg(test)]
mod tests {
    use super::base64;

    #[test]
    fn base64_matches_the_standard() {
        assert_eq!(base64(b""), "");
        assert_eq!(base64(b"f"), "Zg==");
        assert_eq!(base64(b"fo"), "Zm8=");
        assert_eq!(base64(b"foo"), "Zm9v");
        assert_eq!(base64(b"foobar"), "Zm9vYmFy");
    }
}
