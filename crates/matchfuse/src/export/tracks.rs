//! Landmark tracks of the colour features for the COLMAP model: the
//! colour correspondences of the pairs the map kept, merged across pairs
//! (union-find over features); a track's position is the mean of its
//! features at the fragments' world poses, and each feature is seen in the
//! keyframe it was detected in, at the pixel it was detected at (its
//! fragment-coordinate position projected back through that frame's pose
//! in the fragment, which undoes the lifting), so a track's reprojection
//! error measures how well the final poses agree. Tracks seen in fewer
//! than two frames are left out. Geometric features come from fused
//! clouds, not from one frame, so they have no image to be seen in.
//!
//! Cost: O(correspondences · α) for the union-find, O(features) after.

use super::Track;
use crate::features::FragmentFeatures;
use crate::geometry::{Intrinsics, Pose};
use crate::registration::fragment_pairs::PairRecord;
use nalgebra::Vector3;
use std::collections::{BTreeMap, HashMap};

/// What the tracks are built from.
pub struct TrackInput<'a> {
    /// Each fragment's colour features (None: the run had none).
    pub features: &'a [Option<FragmentFeatures>],
    /// The verified pairs the map kept.
    pub pairs: &'a [&'a PairRecord],
    /// world_from_fragment of each fragment (the optimised poses).
    pub fragment_poses: &'a [Pose],
    /// Per fragment, fragment_from_camera by dataset frame index.
    pub local_poses: &'a [HashMap<usize, Pose>],
    /// The exported image of each dataset frame index.
    pub image_of: &'a HashMap<usize, usize>,
    pub intrinsics: &'a Intrinsics,
}

fn root(parent: &mut [usize], mut i: usize) -> usize {
    while parent[i] != i {
        parent[i] = parent[parent[i]];
        i = parent[i];
    }
    i
}

/// The tracks (see the module documentation).
pub fn colour_tracks(inp: &TrackInput) -> Vec<Track> {
    let (feats, pairs, fragment_poses, local_poses, image_of, k) =
        (inp.features, inp.pairs, inp.fragment_poses, inp.local_poses, inp.image_of, inp.intrinsics);
    // Union-find over (fragment, feature) ids.
    let offset: Vec<usize> = feats
        .iter()
        .scan(0, |acc, f| {
            let o = *acc;
            *acc += f.as_ref().map_or(0, |f| f.len());
            Some(o)
        })
        .collect();
    let total = offset.last().copied().unwrap_or(0) + feats.last().and_then(|f| f.as_ref()).map_or(0, |f| f.len());
    let mut parent: Vec<usize> = (0..total).collect();
    for r in pairs {
        if feats.get(r.a).is_none_or(|f| f.is_none()) || feats.get(r.b).is_none_or(|f| f.is_none()) {
            continue;
        }
        let (na, nb) = (feats[r.a].as_ref().unwrap().len(), feats[r.b].as_ref().unwrap().len());
        for c in r.correspondences.iter().filter(|c| c.source == 1 && (c.a as usize) < na && (c.b as usize) < nb) {
            let (x, y) = (root(&mut parent, offset[r.a] + c.a as usize), root(&mut parent, offset[r.b] + c.b as usize));
            if x != y {
                parent[x.max(y)] = x.min(y);
            }
        }
    }
    let mut members: BTreeMap<usize, Vec<(usize, usize)>> = Default::default();
    for (k, f) in feats.iter().enumerate() {
        for i in 0..f.as_ref().map_or(0, |f| f.len()) {
            let r = root(&mut parent, offset[k] + i);
            members.entry(r).or_default().push((k, i));
        }
    }
    let mut tracks = Vec::new();
    for (_, m) in members {
        if m.len() < 2 {
            continue;
        }
        let world: Vec<Vector3<f64>> = m
            .iter()
            .map(|&(f, i)| {
                let p = feats[f].as_ref().unwrap().points[i];
                (fragment_poses[f] * nalgebra::Point3::new(p[0] as f64, p[1] as f64, p[2] as f64)).coords
            })
            .collect();
        let x = world.iter().sum::<Vector3<f64>>() / world.len() as f64;
        let mut obs: Vec<(usize, [f64; 2])> = Vec::new();
        for &(f, i) in &m {
            let feat = feats[f].as_ref().unwrap();
            let frame = feat.frames[i] as usize;
            let Some(&n) = image_of.get(&frame) else { continue };
            if obs.iter().any(|o| o.0 == n) {
                continue;
            }
            let Some(local) = local_poses[f].get(&frame) else { continue };
            let p = feat.points[i];
            let c = local.inverse() * nalgebra::Point3::new(p[0] as f64, p[1] as f64, p[2] as f64);
            if c.z <= 0.0 {
                continue;
            }
            let (u, v) = (k.fx * c.x / c.z + k.cx, k.fy * c.y / c.z + k.cy);
            if u >= -0.5 && v >= -0.5 && u < k.width as f64 - 0.5 && v < k.height as f64 - 0.5 {
                obs.push((n, [u, v]));
            }
        }
        if obs.len() >= 2 {
            tracks.push(Track { position: [x.x, x.y, x.z], observations: obs });
        }
    }
    tracks
}
