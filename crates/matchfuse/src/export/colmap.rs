//! The COLMAP text model (`cameras.txt`, `images.txt`, `points3D.txt`),
//! as COLMAP's `model_converter` and pycolmap read it. Images are numbered
//! from 1 in frame order and hold world-to-camera poses (`QW QX QY QZ TX TY
//! TZ`) and the 2-D points where each landmark track was seen; the 3-D
//! points are the landmark tracks (with their observations, grey), then
//! the scene's points with their colours and empty tracks.

use super::ExportScene;
use crate::error::{Error, Result};
use crate::geometry::Pose;
use crate::util::atomic::write_file;
use std::path::Path;

/// Write the three files into `dir`.
pub fn write(dir: &Path, scene: &ExportScene) -> Result<()> {
    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    let k = &scene.intrinsics;
    let cameras = dir.join("cameras.txt");
    write_text(&cameras, |w| {
        writeln!(w, "# Camera list with one line of data per camera:")?;
        writeln!(w, "#   CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]")?;
        writeln!(w, "# Number of cameras: 1")?;
        // COLMAP puts pixel (0, 0)'s centre at (0.5, 0.5).
        writeln!(w, "1 PINHOLE {} {} {} {} {} {}", k.width, k.height, k.fx, k.fy, k.cx + 0.5, k.cy + 0.5)
    })?;
    let images = dir.join("images.txt");
    write_text(&images, |w| {
        writeln!(w, "# Image list with two lines of data per image:")?;
        writeln!(w, "#   IMAGE_ID, QW, QX, QY, QZ, TX, TY, TZ, CAMERA_ID, NAME")?;
        writeln!(w, "#   POINTS2D[] as (X, Y, POINT3D_ID)")?;
        writeln!(
            w,
            "# Number of images: {}; image names relative to {}",
            scene.frames.len(),
            scene.image_root.display()
        )?;
        // Each image's 2-D points: (x, y, POINT3D_ID), COLMAP's pixel convention.
        let mut points2d: Vec<Vec<(f64, f64, usize)>> = vec![Vec::new(); scene.frames.len()];
        for (id, t) in scene.tracks.iter().enumerate() {
            for &(i, [u, v]) in &t.observations {
                points2d[i].push((u + 0.5, v + 0.5, id + 1));
            }
        }
        for (n, f) in scene.frames.iter().enumerate() {
            let (q, t) = world_to_camera(&f.pose);
            writeln!(
                w,
                "{} {:.17} {:.17} {:.17} {:.17} {:.17} {:.17} {:.17} 1 {}",
                n + 1,
                q[0],
                q[1],
                q[2],
                q[3],
                t[0],
                t[1],
                t[2],
                f.image.strip_prefix(&scene.image_root).unwrap_or(&f.image).display()
            )?;
            let line: Vec<String> = points2d[n].iter().map(|(x, y, id)| format!("{x:.3} {y:.3} {id}")).collect();
            writeln!(w, "{}", line.join(" "))?;
        }
        Ok(())
    })?;
    let points = dir.join("points3D.txt");
    write_text(&points, |w| {
        writeln!(w, "# 3D point list with one line of data per point:")?;
        writeln!(w, "#   POINT3D_ID, X, Y, Z, R, G, B, ERROR, TRACK[] as (IMAGE_ID, POINT2D_IDX)")?;
        writeln!(w, "# Number of points: {}", scene.tracks.len() + scene.points.len())?;
        // A track's entry for each image it was seen in: (IMAGE_ID, index of its 2-D point there).
        let mut next = vec![0usize; scene.frames.len()];
        for (id, t) in scene.tracks.iter().enumerate() {
            let p = t.position;
            let mut entry = String::new();
            for &(i, _) in &t.observations {
                entry.push_str(&format!(" {} {}", i + 1, next[i]));
                next[i] += 1;
            }
            writeln!(w, "{} {} {} {} 128 128 128 0{entry}", id + 1, p[0], p[1], p[2])?;
        }
        let first = scene.tracks.len() + 1;
        for (n, p) in scene.points.iter().enumerate() {
            let c = scene.colours.get(n).copied().unwrap_or([128, 128, 128]);
            writeln!(w, "{} {} {} {} {} {} {} 0", first + n, p[0], p[1], p[2], c[0], c[1], c[2])?;
        }
        Ok(())
    })
}

/// Write a text file atomically, its I/O errors naming `path`.
fn write_text(path: &Path, body: impl FnOnce(&mut dyn std::io::Write) -> std::io::Result<()>) -> Result<()> {
    write_file(path, |w| body(w).map_err(|e| Error::io(path, e)))
}

/// COLMAP's pose of an image: the world-to-camera rotation as `[w, x, y,
/// z]` and translation.
pub fn world_to_camera(world_from_camera: &Pose) -> ([f64; 4], [f64; 3]) {
    let cw = world_from_camera.inverse();
    let q = cw.rotation;
    let t = cw.translation.vector;
    ([q.w, q.i, q.j, q.k], [t.x, t.y, t.z])
}

/// Read `images.txt` back: each image's name and world_from_camera.
pub fn read_images(path: &Path) -> Result<Vec<(String, Pose)>> {
    let text = crate::io::text::read_text(path)?;
    let mut out = Vec::new();
    let mut lines = text.lines().enumerate().filter(|(_, l)| !l.starts_with('#'));
    while let Some((n, line)) = lines.next() {
        let f: Vec<&str> = line.split_whitespace().collect();
        if f.len() < 10 {
            return Err(Error::input(
                path,
                format!("line {}: expected IMAGE_ID QW QX QY QZ TX TY TZ CAMERA_ID NAME", n + 1),
            ));
        }
        let v: Vec<f64> = f[1..8]
            .iter()
            .map(|s| s.parse::<f64>().map_err(|_| Error::input(path, format!("line {}: `{s}` is not a number", n + 1))))
            .collect::<Result<_>>()?;
        let q = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(v[0], v[1], v[2], v[3]));
        let cw = Pose::from_parts(nalgebra::Translation3::new(v[4], v[5], v[6]), q);
        out.push((f[9..].join(" "), cw.inverse()));
        lines.next(); // the POINTS2D line
    }
    Ok(out)
}
