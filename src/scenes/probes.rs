//! Probe points for meshes without a benchmark probe list: vertices far
//! from the fixed region and spread over the body.

use nalgebra::Vector3;

/// `count` vertex indices, farthest-point sampled among the vertices whose
/// distance to the nearest fixed vertex is at least `min_share` of the
/// largest such distance: the first is the vertex farthest from the fixed
/// region, each next one the candidate farthest from those already taken.
/// Deterministic (ties: lowest index). Empty when `fixed` is empty.
pub fn far_vertices(vertices: &[Vector3<f64>], fixed: &[usize], count: usize, min_share: f64) -> Vec<usize> {
    if fixed.is_empty() || vertices.is_empty() {
        return Vec::new();
    }
    let dist: Vec<f64> = vertices
        .iter()
        .map(|x| {
            fixed
                .iter()
                .map(|&f| (vertices[f] - x).norm())
                .fold(f64::INFINITY, f64::min)
        })
        .collect();
    let far = dist.iter().copied().fold(0.0, f64::max);
    let candidates: Vec<usize> = (0..vertices.len()).filter(|&v| dist[v] >= min_share * far).collect();
    let argmax = |score: &dyn Fn(usize) -> f64| {
        candidates
            .iter()
            .copied()
            .fold(None, |best: Option<(usize, f64)>, v| {
                let s = score(v);
                match best {
                    Some((_, b)) if b >= s => best,
                    _ => Some((v, s)),
                }
            })
            .map(|(v, _)| v)
    };
    let mut out: Vec<usize> = argmax(&|v| dist[v]).into_iter().collect();
    while out.len() < count.min(candidates.len()) {
        let spread = |v: usize| {
            out.iter()
                .map(|&o| (vertices[o] - vertices[v]).norm())
                .fold(f64::INFINITY, f64::min)
        };
        match argmax(&spread) {
            Some(v) if !out.contains(&v) => out.push(v),
            _ => break,
        }
    }
    out
}
