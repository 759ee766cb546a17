//! The shortlist of candidate partners per fragment, so that the exact
//! retrieval score (mutual ratio-test matches between descriptor subsets,
//! `fragment_pairs::candidates`) is computed for `fragments · shortlist`
//! pairs instead of all `fragments²/2`.
//!
//! Each fragment is summarised by a bag of visual words per modality (Sivic
//! and Zisserman 2003): a vocabulary of `WORDS` centres found by k-means on
//! a bounded sample of every fragment's retrieval descriptors, each
//! descriptor counted on its nearest centre, the counts weighted by inverse
//! document frequency and normalised. A fragment's shortlist is the
//! `shortlist` others of highest cosine similarity (both modalities summed).
//!
//! Cost: the vocabulary O(min(fragments · R, SAMPLE) · WORDS · d · ITERS),
//! the words O(fragments · R · WORDS · d), the similarities
//! O(fragments² · WORDS) multiply-adds (with 64 words per modality, about
//! 10¹⁰ for 10⁴ fragments), so the expensive score grows linearly with the
//! fragments.

use crate::descriptor::matching::nearest;
use rayon::prelude::*;

/// Words per modality.
pub const WORDS: usize = 64;
/// Descriptors the vocabulary is fitted on, at most (spread evenly over the fragments).
const SAMPLE: usize = 16_384;
/// Lloyd iterations.
const ITERS: usize = 8;

/// One modality's retrieval descriptors, per fragment (row-major, `dim` wide).
pub struct Modality<'a> {
    pub per_fragment: Vec<&'a [f32]>,
    pub dim: usize,
}

/// For each fragment, the others it is compared with exactly: its
/// `shortlist` most similar by bag of words, ties by index. With
/// `shortlist ≥ fragments − 1`, every other fragment.
pub fn shortlists(modalities: &[Modality], n: usize, shortlist: usize) -> Vec<Vec<usize>> {
    if shortlist + 1 >= n {
        return (0..n).map(|a| (0..n).filter(|&b| b != a).collect()).collect();
    }
    // Per fragment, the concatenated normalised histograms of all modalities.
    let mut bags = vec![Vec::new(); n];
    for m in modalities {
        for (bag, h) in bags.iter_mut().zip(bags_of_words(m, n)) {
            bag.extend(h);
        }
    }
    (0..n)
        .into_par_iter()
        .map(|a| {
            let mut sims: Vec<(usize, f32)> = (0..n)
                .filter(|&b| b != a)
                .map(|b| (b, bags[a].iter().zip(&bags[b]).map(|(x, y)| x * y).sum::<f32>()))
                .collect();
            sims.sort_by(|x, y| y.1.total_cmp(&x.1).then(x.0.cmp(&y.0)));
            let mut keep: Vec<usize> = sims.into_iter().take(shortlist).map(|(b, _)| b).collect();
            keep.sort_unstable();
            keep
        })
        .collect()
}

/// Each fragment's idf-weighted, L2-normalised word histogram (`WORDS`
/// values; zeros for a fragment without descriptors of the modality).
fn bags_of_words(m: &Modality, n: usize) -> Vec<Vec<f32>> {
    let d = m.dim;
    let total: usize = m.per_fragment.iter().map(|f| f.len() / d).sum();
    if total < WORDS {
        return vec![vec![0.0; WORDS]; n];
    }
    let centres = vocabulary(m, total);
    let counts: Vec<Vec<f32>> = m
        .per_fragment
        .par_iter()
        .map(|f| {
            let mut h = vec![0.0f32; WORDS];
            if !f.is_empty() {
                for (w, _, _) in nearest(f, &centres, d).a_to_b {
                    h[w] += 1.0;
                }
            }
            h
        })
        .collect();
    // Inverse document frequency: words every fragment has say little.
    let idf: Vec<f32> = (0..WORDS)
        .map(|w| {
            let df = counts.iter().filter(|h| h[w] > 0.0).count();
            ((n as f32 + 1.0) / (df as f32 + 1.0)).ln()
        })
        .collect();
    counts
        .into_iter()
        .map(|mut h| {
            h.iter_mut().zip(&idf).for_each(|(x, i)| *x *= i);
            let norm = h.iter().map(|x| x * x).sum::<f32>().sqrt();
            if norm > 0.0 {
                h.iter_mut().for_each(|x| *x /= norm);
            }
            h
        })
        .collect()
}

/// k-means centres (`WORDS × d`, row-major) on an even sample of the
/// descriptors, started from evenly spaced samples: deterministic.
fn vocabulary(m: &Modality, total: usize) -> Vec<f32> {
    let d = m.dim;
    let step = (total as f64 / SAMPLE as f64).max(1.0);
    let all = m.per_fragment.iter().flat_map(|f| f.chunks_exact(d));
    let mut sample: Vec<f32> = Vec::with_capacity(total.min(SAMPLE) * d);
    let mut next = 0.0f64;
    for (i, row) in all.enumerate() {
        if i as f64 >= next {
            sample.extend_from_slice(row);
            next += step;
        }
    }
    let s = sample.len() / d;
    let mut centres: Vec<f32> = (0..WORDS).flat_map(|w| sample[(w * s / WORDS) * d..][..d].to_vec()).collect();
    for _ in 0..ITERS {
        let assign = nearest(&sample, &centres, d).a_to_b;
        let mut sums = vec![0.0f64; WORDS * d];
        let mut count = vec![0usize; WORDS];
        for (row, &(w, _, _)) in sample.chunks_exact(d).zip(&assign) {
            count[w] += 1;
            sums[w * d..(w + 1) * d].iter_mut().zip(row).for_each(|(s, &x)| *s += x as f64);
        }
        // An empty word keeps its centre.
        for w in (0..WORDS).filter(|&w| count[w] > 0) {
            for j in 0..d {
                centres[w * d + j] = (sums[w * d + j] / count[w] as f64) as f32;
            }
        }
    }
    centres
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::util::rng::Rng;

    /// Fragments drawn from a few "places": each place's descriptors
    /// cluster around its own centres; fragments of a place shortlist each other.
    #[test]
    fn fragments_of_one_place_shortlist_each_other() {
        let (d, places, per_place, r) = (16, 6, 4, 200);
        let mut rng = Rng::new(7);
        let place_centres: Vec<Vec<Vec<f32>>> = (0..places)
            .map(|_| (0..12).map(|_| (0..d).map(|_| rng.range(-1.0, 1.0) as f32).collect()).collect())
            .collect();
        let frags: Vec<Vec<f32>> = (0..places * per_place)
            .map(|f| {
                let c = &place_centres[f / per_place];
                (0..r)
                    .flat_map(|i| {
                        c[i % c.len()].iter().map(|x| x + 0.05 * rng.range(-1.0, 1.0) as f32).collect::<Vec<_>>()
                    })
                    .collect()
            })
            .collect();
        let m = Modality { per_fragment: frags.iter().map(|f| f.as_slice()).collect(), dim: d };
        let n = places * per_place;
        let lists = shortlists(&[m], n, per_place - 1);
        let mut right = 0;
        for (a, l) in lists.iter().enumerate() {
            assert_eq!(l.len(), per_place - 1);
            right += l.iter().filter(|&&b| b / per_place == a / per_place).count();
        }
        // Nearly every shortlisted partner is of the same place (random: 3 of 23).
        assert!(right as f64 >= 0.9 * (n * (per_place - 1)) as f64, "{right} of {}", n * (per_place - 1));
    }

    #[test]
    fn a_long_shortlist_is_everyone() {
        let f = vec![0.0f32; 64 * 4];
        let m = Modality { per_fragment: vec![&f; 5], dim: 4 };
        assert_eq!(shortlists(&[m], 5, 4)[2], vec![0, 1, 3, 4]);
    }
}
