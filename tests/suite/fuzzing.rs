//! Seeded mutation fuzzing of the file readers: valid samples of every
//! format we read (PLY, `.log`, `.info`, TUM trajectories, BA problems,
//! intrinsics and pose matrices, camera sidecars, network weights (ours and
//! Marvin's), fragment feature files, YAML scenes and pipeline configs,
//! depth and colour PNGs) are mutated (bit flips, byte overwrites,
//! truncations, deletions, duplications, splices of another sample, numbers
//! swapped for huge, negative, fractional or non-finite ones, lines
//! duplicated, dropped or swapped) and handed to the library's reader. Every
//! call must return an error or a value: a panic, a call slower than
//! [`SLOW_SECONDS`] or (with an allocation probe) a peak allocation above
//! the target's bound is a finding. `cargo test` runs a few thousand cases;
//! `tools/fuzz N` runs N.

use matchfuse::util::rng::Rng;
use std::path::Path;
use std::time::Instant;

/// A call slower than this is reported (a hang never returns at all).
pub const SLOW_SECONDS: f64 = 2.0;

/// One reader under test.
pub struct Target {
    pub name: &'static str,
    /// Valid samples to mutate.
    pub seeds: Vec<Vec<u8>>,
    /// Read `input`; `scratch` is a private folder for readers that take a path.
    pub read: fn(&[u8], &Path) -> Result<(), String>,
    /// Most bytes the reader may allocate at once for an input of `n` bytes.
    pub bound: fn(usize) -> usize,
}

/// Measures the peak of live heap bytes on this thread (the test binary's
/// counting allocator); without one, bounds are not checked.
pub trait AllocProbe {
    fn reset(&self);
    fn peak(&self) -> usize;
}

/// What one target's run found.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct TargetReport {
    pub name: String,
    pub executions: usize,
    /// Inputs the reader accepted.
    pub accepted: usize,
    /// Inputs the reader refused with an error.
    pub rejected: usize,
    /// Largest peak allocation seen, and its ratio to the input's size.
    pub max_peak_bytes: usize,
    pub findings: Vec<Finding>,
}

#[derive(Debug, Clone, serde::Serialize)]
pub struct Finding {
    /// panic, slow or allocation.
    pub kind: String,
    pub detail: String,
    /// The input, lossily as text (the first 2000 bytes).
    pub input: String,
}

/// Run `n` executions spread over `targets`, mutations seeded by `seed`.
/// `scratch` must be a writable folder.
pub fn run(
    n: usize,
    seed: u64,
    targets: &[Target],
    scratch: &Path,
    probe: Option<&dyn AllocProbe>,
    mut progress: impl FnMut(usize),
) -> Vec<TargetReport> {
    let mut reports: Vec<TargetReport> =
        targets.iter().map(|t| TargetReport { name: t.name.into(), ..Default::default() }).collect();
    let mut rng = Rng::new(seed);
    for i in 0..n {
        let k = i % targets.len();
        let t = &targets[k];
        let input = mutate(&mut rng, &t.seeds);
        if let Some(p) = probe {
            p.reset();
        }
        let start = Instant::now();
        let outcome = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| (t.read)(&input, scratch)));
        let secs = start.elapsed().as_secs_f64();
        let r = &mut reports[k];
        r.executions += 1;
        let mut finding = |kind: &str, detail: String| {
            if r.findings.len() < 20 {
                let shown = &input[..input.len().min(2000)];
                r.findings.push(Finding {
                    kind: kind.into(),
                    detail,
                    input: String::from_utf8_lossy(shown).into_owned(),
                });
            }
        };
        match outcome {
            Ok(Ok(())) => r.accepted += 1,
            Ok(Err(_)) => r.rejected += 1,
            Err(e) => {
                let msg = e
                    .downcast_ref::<String>()
                    .cloned()
                    .or_else(|| e.downcast_ref::<&str>().map(|s| s.to_string()))
                    .unwrap_or_default();
                finding("panic", msg);
            }
        }
        if secs > SLOW_SECONDS {
            finding("slow", format!("{secs:.1} s for {} bytes", input.len()));
        }
        if let Some(p) = probe {
            let peak = p.peak();
            r.max_peak_bytes = r.max_peak_bytes.max(peak);
            if peak > (t.bound)(input.len()) {
                finding("allocation", format!("{peak} bytes for {} input bytes", input.len()));
            }
        }
        progress(i + 1);
    }
    reports
}

/// Numbers that break readers: huge, negative, fractional, non-finite.
const NASTY: [&str; 14] = [
    "-1",
    "0",
    "-7",
    "1.7",
    "1e308",
    "-1e308",
    "nan",
    "inf",
    "-inf",
    "4294967296",
    "18446744073709551616",
    "1000000000000",
    "-0",
    "999",
];

/// A mutated copy of one of `seeds` (one to four stacked mutations).
pub fn mutate(rng: &mut Rng, seeds: &[Vec<u8>]) -> Vec<u8> {
    let mut b = seeds[rng.below(seeds.len())].clone();
    for _ in 0..1 + rng.below(4) {
        let n = b.len();
        match rng.below(10) {
            0 if n > 0 => {
                let i = rng.below(n);
                b[i] ^= 1 << rng.below(8);
            }
            1 if n > 0 => {
                let i = rng.below(n);
                b[i] = [0u8, 0xff, b'\n', b' ', b'-', b'9', b'.', b'e'][rng.below(8)];
            }
            2 if n > 0 => b.truncate(rng.below(n)),
            3 if n > 0 => {
                let a = rng.below(n);
                let e = (a + 1 + rng.below(64)).min(n);
                b.drain(a..e);
            }
            4 if n > 0 => {
                let a = rng.below(n);
                let e = (a + 1 + rng.below(256)).min(n);
                let chunk = b[a..e].to_vec();
                let at = rng.below(n + 1);
                b.splice(at..at, chunk);
            }
            5 => {
                let other = &seeds[rng.below(seeds.len())];
                if !other.is_empty() && n > 0 {
                    let a = rng.below(other.len());
                    let e = (a + 1 + rng.below(512)).min(other.len());
                    let at = rng.below(n);
                    let to = (at + rng.below(512)).min(n);
                    b.splice(at..to, other[a..e].iter().copied());
                }
            }
            6..=7 => replace_number(rng, &mut b),
            8 => line_op(rng, &mut b),
            _ => {
                // A run of one byte (long lines, long tokens).
                let at = rng.below(n + 1);
                let byte = [b'9', b' ', b'\n', b'0'][rng.below(4)];
                b.splice(at..at, std::iter::repeat_n(byte, 1 + rng.below(4096)));
            }
        }
    }
    b
}

/// Replace one ASCII number token with one of [`NASTY`].
fn replace_number(rng: &mut Rng, b: &mut Vec<u8>) {
    let starts: Vec<usize> = (0..b.len())
        .filter(|&i| {
            let c = b[i];
            (c.is_ascii_digit() || c == b'-') && (i == 0 || !(b[i - 1].is_ascii_alphanumeric() || b[i - 1] == b'.'))
        })
        .collect();
    if starts.is_empty() {
        return;
    }
    let s = starts[rng.below(starts.len())];
    let mut e = s + 1;
    while e < b.len() && (b[e].is_ascii_digit() || matches!(b[e], b'.' | b'e' | b'E' | b'+' | b'-')) {
        e += 1;
    }
    b.splice(s..e, NASTY[rng.below(NASTY.len())].bytes());
}

/// Duplicate, drop or swap whole lines.
fn line_op(rng: &mut Rng, b: &mut Vec<u8>) {
    let text = b.clone();
    let mut lines: Vec<&[u8]> = text.split(|&c| c == b'\n').collect();
    if lines.len() < 2 {
        return;
    }
    let i = rng.below(lines.len());
    let j = rng.below(lines.len());
    match rng.below(3) {
        0 => lines.insert(j, lines[i]),
        1 => {
            lines.remove(i);
        }
        _ => lines.swap(i, j),
    }
    *b = lines.join(&b'\n');
}

fn text(input: &[u8]) -> Result<&str, String> {
    std::str::from_utf8(input).map_err(|_| "not UTF-8".to_string())
}

/// Write `input` to `scratch/name` for readers that take a path.
fn file(input: &[u8], scratch: &Path, name: &str) -> Result<std::path::PathBuf, String> {
    let p = scratch.join(name);
    std::fs::write(&p, input).map_err(|e| format!("scratch: {e}"))?;
    Ok(p)
}

fn err(e: impl std::fmt::Display) -> String {
    e.to_string()
}

/// Text readers keep a few copies of their input (the text, its lines and
/// parsed numbers): 40 bytes a byte, plus 1 MiB.
fn text_bound(n: usize) -> usize {
    40 * n + (1 << 20)
}

/// The PLY reader's stated bound (io::ply::read_mesh): 24 bytes a byte of
/// input for the mesh, plus 1 MiB.
fn ply_bound(n: usize) -> usize {
    24 * n + (1 << 20)
}

/// PNG decoding allocates what the (size-checked) header declares, capped
/// at 1 GiB by the decoder's limits (io::images).
fn png_bound(_: usize) -> usize {
    (1 << 30) + (1 << 20)
}

/// YAML: yaml_serde's event tree and our merged copy, 200 bytes a byte.
fn yaml_bound(n: usize) -> usize {
    200 * n + (4 << 20)
}

fn read_ply(input: &[u8], _: &Path) -> Result<(), String> {
    matchfuse::io::ply::read_mesh(input).map(|_| ())
}

fn read_pair_log(input: &[u8], _: &Path) -> Result<(), String> {
    let p = Path::new("fuzz.log");
    let blocks = matchfuse::io::trajectory::parse_log_lines(text(input)?, p).map_err(err)?;
    matchfuse::eval::registration::check_pair_log(&blocks, None, p).map_err(err)?;
    let entries: Vec<_> = blocks.into_iter().map(|(_, e)| e).collect();
    matchfuse::io::trajectory::log_to_trajectory(&entries, p).map(|_| ()).map_err(err)
}

fn read_trajectory_log(input: &[u8], _: &Path) -> Result<(), String> {
    let p = Path::new("trajectory.log");
    let entries = matchfuse::io::trajectory::parse_log(text(input)?, p).map_err(err)?;
    matchfuse::io::trajectory::log_to_trajectory(&entries, p).map(|_| ()).map_err(err)
}

fn read_info(input: &[u8], _: &Path) -> Result<(), String> {
    matchfuse::eval::registration::parse_info(text(input)?, Path::new("gt.info")).map(|_| ()).map_err(err)
}

fn read_tum(input: &[u8], _: &Path) -> Result<(), String> {
    matchfuse::io::trajectory::parse_tum(text(input)?, Path::new("gt.txt"), true).map(|_| ()).map_err(err)
}

fn read_ba(input: &[u8], _: &Path) -> Result<(), String> {
    matchfuse::ba::read_text(text(input)?).map(|_| ())
}

fn read_matrices(input: &[u8], _: &Path) -> Result<(), String> {
    let t = text(input)?;
    let p = Path::new("m.txt");
    let a = matchfuse::io::text::parse_matrix4(t, p).map(|_| ());
    let b = matchfuse::io::text::parse_rows(t, p).and_then(|rows| {
        let v = matchfuse::io::text::matrix_rows(&rows, 0, 3, 3, p, "a 3x3 matrix")?;
        matchfuse::io::text::check_intrinsic_matrix(&nalgebra::Matrix3::from_row_slice(&v), p)
    });
    a.or(b).map_err(err)
}

fn read_camera(input: &[u8], _: &Path) -> Result<(), String> {
    matchfuse::io::camera::parse_camera(text(input)?, Path::new("camera.txt")).map(|_| ()).map_err(err)
}

fn read_weights(input: &[u8], _: &Path) -> Result<(), String> {
    matchfuse::nn::weights::from_bytes(input, Path::new("w.mfnet")).map(|_| ()).map_err(err)
}

fn read_marvin(input: &[u8], _: &Path) -> Result<(), String> {
    matchfuse::nn::marvin::from_bytes(input, Path::new("w.marvin")).map(|_| ()).map_err(err)
}

fn read_features(input: &[u8], _: &Path) -> Result<(), String> {
    matchfuse::features::FragmentFeatures::from_bytes(input, Path::new("geometry_0.bin")).map(|_| ()).map_err(err)
}

/// Binary readers hold the parsed values beside their input: 4 bytes a byte
/// (f64 to f32 conversions at most double), plus 1 MiB.
fn binary_bound(n: usize) -> usize {
    4 * n + (1 << 20)
}

fn read_scene(input: &[u8], scratch: &Path) -> Result<(), String> {
    let p = file(input, scratch, "scene.yaml")?;
    matchfuse::config::load_scene(&p).map(|_| ()).map_err(err)
}

fn read_pipeline(input: &[u8], scratch: &Path) -> Result<(), String> {
    let p = file(input, scratch, "pipeline.yaml")?;
    matchfuse::config::load_pipeline(&p).map(|_| ()).map_err(err)
}

fn read_depth(input: &[u8], scratch: &Path) -> Result<(), String> {
    let p = file(input, scratch, "depth.png")?;
    matchfuse::io::images::read_depth_raw(&p).map(|_| ()).map_err(err)
}

fn read_colour(input: &[u8], scratch: &Path) -> Result<(), String> {
    let p = file(input, scratch, "colour.png")?;
    matchfuse::io::images::read_color(&p).map(|_| ()).map_err(err)
}

/// Every reader with generated valid samples; `extra` adds samples by
/// target name (e.g. real files copied into tests/data).
pub fn targets(extra: &[(&str, Vec<u8>)]) -> Vec<Target> {
    use matchfuse::io::ply::{write_mesh, Mesh, PlyFormat};
    let mesh = Mesh {
        vertices: vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.5], [0.25, 1.0, -2.0], [0.5, 0.5, 0.5]],
        colors: vec![[1, 2, 3], [250, 0, 7], [9, 9, 9], [0, 0, 0]],
        normals: vec![[0.0, 0.0, 1.0], [0.6, 0.8, 0.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]],
        triangles: vec![[0, 1, 2], [1, 2, 3]],
    };
    let mut plys = Vec::new();
    for fmt in [PlyFormat::Ascii, PlyFormat::BinaryLittleEndian] {
        let mut b = Vec::new();
        write_mesh(&mut b, &mesh, fmt).expect("in memory");
        plys.push(b);
        let mut b = Vec::new();
        let cloud = Mesh { vertices: mesh.vertices.clone(), ..Default::default() };
        write_mesh(&mut b, &cloud, fmt).expect("in memory");
        plys.push(b);
    }
    let m4 = "1 0 0 0.5\n0 1 0 -0.25\n0 0 1 2\n0 0 0 1\n";
    let rot = "0 -1 0 0.1\n1 0 0 0.2\n0 0 1 0.3\n0 0 0 1\n";
    let logs = vec![format!("0 2 4\n{m4}0 3 4\n{rot}1 3 4\n{m4}").into_bytes()];
    let trajectories = vec![format!("0 0 10\n{m4}1 1 10\n{rot}").into_bytes()];
    let info6: String =
        (0..6).map(|r| (0..6).map(|c| if r == c { "5000 " } else { "1.5 " }).collect::<String>() + "\n").collect();
    let infos = vec![format!("0 2 4\n{info6}1 3 4\n{info6}").into_bytes()];
    let tums = vec![b"# timestamp tx ty tz qx qy qz qw\n1305031102.175304 1.3405 0.6266 1.6575 0.6574 0.6126 -0.2949 -0.3248\n1305031102.211214 1.3303 0.6256 1.6464 0.6579 0.6161 -0.2932 -0.3189\n".to_vec()];
    let ba = {
        let p = matchfuse::ba::synthetic_problem(4, 6, 3, 7);
        let mut b = Vec::new();
        matchfuse::ba::write_text(&p, &matchfuse::ba::BaParams::default(), &mut b).expect("in memory");
        vec![b]
    };
    let mats = vec![m4.as_bytes().to_vec(), b"585 0 320\n0 585 240\n0 0 1\n".to_vec()];
    let cams = vec![
        b"640 480 585 585 320 240\n".to_vec(),
        b"# width height fx fy cx cy\n320 240 262.5 262.5 159.5 119.5\n".to_vec(),
    ];
    let scenes = vec![
        b"name: demo\nsource:\n  synthetic:\n    seed: 1\n    frames: 300\n    noise: kinect\n    camera: {width: 320, height: 240, fx: 262.5, fy: 262.5, cx: 159.5, cy: 119.5}\n    room:\n      width_m: 4.5\n      length_m: 4.0\n    trajectory:\n      loops: 1.0\noutput: out\noverrides:\n  fragment: {frames: 20}\n  features: {keypoints: 1500}\n  tsdf:\n    voxel_size_m: 0.01\n".to_vec(),
    ];
    let pipelines = vec![matchfuse::config::pipeline::DEFAULT_PIPELINE_YAML.as_bytes().to_vec()];
    let depth: Vec<u16> = (0..16 * 12).map(|i| (i * 37 % 5000) as u16).collect();
    let depths = vec![matchfuse::io::images::encode_png_u16(16, 12, &depth).expect("encode")];
    let rgb: Vec<u8> = (0..16 * 12 * 3).map(|i| (i * 7 % 256) as u8).collect();
    let colours = vec![matchfuse::io::images::encode_png_rgb(16, 12, &rgb).expect("encode")];
    let net = matchfuse::nn::Network::new(0.125, 3);
    let weights = vec![matchfuse::nn::weights::to_bytes(&net)];
    let marvin = vec![matchfuse::nn::marvin::write_tensors(&matchfuse::nn::marvin::to_tensors(&net))];
    let feats = matchfuse::features::FragmentFeatures {
        points: vec![[0.0, 1.0, 2.0], [3.0, 4.0, 5.0]],
        sigma: vec![0.01, 0.02],
        frames: vec![0, 7],
        dim: 4,
        descriptors: vec![0.5; 8],
    };
    let features = vec![feats.to_bytes()];
    let mut t = vec![
        Target { name: "ply", seeds: plys, read: read_ply, bound: ply_bound },
        Target { name: "log", seeds: logs, read: read_pair_log, bound: text_bound },
        Target { name: "trajectory-log", seeds: trajectories, read: read_trajectory_log, bound: text_bound },
        Target { name: "info", seeds: infos, read: read_info, bound: text_bound },
        Target { name: "tum", seeds: tums, read: read_tum, bound: text_bound },
        Target { name: "ba", seeds: ba, read: read_ba, bound: text_bound },
        Target { name: "matrix", seeds: mats, read: read_matrices, bound: text_bound },
        Target { name: "camera", seeds: cams, read: read_camera, bound: text_bound },
        Target { name: "weights", seeds: weights, read: read_weights, bound: binary_bound },
        Target { name: "marvin", seeds: marvin, read: read_marvin, bound: binary_bound },
        Target { name: "features", seeds: features, read: read_features, bound: binary_bound },
        Target { name: "scene", seeds: scenes, read: read_scene, bound: yaml_bound },
        Target { name: "pipeline", seeds: pipelines, read: read_pipeline, bound: yaml_bound },
        Target { name: "depth-png", seeds: depths, read: read_depth, bound: png_bound },
        Target { name: "colour-png", seeds: colours, read: read_colour, bound: png_bound },
    ];
    for (name, bytes) in extra {
        if let Some(target) = t.iter_mut().find(|x| x.name == *name) {
            target.seeds.push(bytes.clone());
        }
    }
    t
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_seed_is_valid() {
        let dir = tempfile::tempdir().unwrap();
        for t in targets(&[]) {
            for s in &t.seeds {
                (t.read)(s, dir.path()).unwrap_or_else(|e| panic!("{}: {e}", t.name));
            }
        }
    }

    #[test]
    fn mutations_are_seeded() {
        let seeds = vec![b"1 2 3\n4 5 6\n".to_vec()];
        let a: Vec<Vec<u8>> = (0..20).map(|_| ()).scan(Rng::new(3), |r, _| Some(mutate(r, &seeds))).collect();
        let b: Vec<Vec<u8>> = (0..20).map(|_| ()).scan(Rng::new(3), |r, _| Some(mutate(r, &seeds))).collect();
        assert_eq!(a, b);
        assert!(a.iter().any(|m| m != &seeds[0]));
    }
}
