use nalgebra::Vector3;

use super::{BoundingBox, TetMesh, geometry::signed_volume};

/// The benchmark grid of BENCHMARKS.md: `cells[0] x cells[1] x cells[2]`
/// cubes over `bbox`, vertex (i, j, k) at index i + (nx+1)(j + (ny+1)k), every
/// cell split into the six Kuhn tets that share its diagonal v000–v111, each
/// reordered to positive volume.
pub fn grid(bbox: &BoundingBox, cells: [usize; 3]) -> TetMesh {
    let [nx, ny, nz] = cells;
    let h = bbox
        .extent()
        .component_div(&Vector3::new(nx as f64, ny as f64, nz as f64));
    let mut vertices = Vec::with_capacity((nx + 1) * (ny + 1) * (nz + 1));
    for k in 0..=nz {
        for j in 0..=ny {
            for i in 0..=nx {
                // Last layer exactly on the box's max so that faces coincide.
                let coord = |n: usize, c: usize, axis: usize| {
                    if c == n {
                        bbox.max[axis]
                    } else {
                        bbox.min[axis] + c as f64 * h[axis]
                    }
                };
                vertices.push(Vector3::new(coord(nx, i, 0), coord(ny, j, 1), coord(nz, k, 2)));
            }
        }
    }
    let index = |i: usize, j: usize, k: usize| i + (nx + 1) * (j + (ny + 1) * k);
    let mut tets = Vec::with_capacity(6 * nx * ny * nz);
    for k in 0..nz {
        for j in 0..ny {
            for i in 0..nx {
                let v = |di, dj, dk| index(i + di, j + dj, k + dk);
                let (v000, v100, v010, v001) = (v(0, 0, 0), v(1, 0, 0), v(0, 1, 0), v(0, 0, 1));
                let (v110, v101, v011, v111) = (v(1, 1, 0), v(1, 0, 1), v(0, 1, 1), v(1, 1, 1));
                for mut tet in [
                    [v000, v100, v110, v111],
                    [v000, v100, v101, v111],
                    [v000, v010, v110, v111],
                    [v000, v010, v011, v111],
                    [v000, v001, v101, v111],
                    [v000, v001, v011, v111],
                ] {
                    let [a, b, c, d] = tet.map(|x| vertices[x]);
                    if signed_volume(&a, &b, &c, &d) < 0.0 {
                        tet.swap(2, 3);
                    }
                    tets.push(tet);
                }
            }
        }
    }
    TetMesh::new(vertices, tets)
}

/// Moves every vertex of a [`grid`] over `bbox` with `cells` by up to
/// `fraction` of its cell along each axis on which it is not on the box's
/// faces (seeded, uniform), so a scene can have a coarse mesh whose
/// element faces follow no plane of the fine layout while its boundary is
/// still the box (a vertex on a face moves within the face). The Kuhn tets'
/// lowest height is 1/sqrt(2) of a unit cell, and a vertex and the opposite
/// face move at most sqrt(2) * fraction each along its normal, so fractions
/// up to 0.2 keep every tet positive; larger ones are clamped to 0.2.
/// `signed` draws the moves, uniform in [-1, 1) (the caller's seeded
/// generator: meshes sit below the crate's `rng` in the layering).
pub fn jitter_grid(
    mesh: &mut TetMesh,
    bbox: &BoundingBox,
    cells: [usize; 3],
    fraction: f64,
    signed: &mut dyn FnMut() -> f64,
) {
    let fraction = fraction.clamp(0.0, 0.2);
    let [nx, ny, nz] = cells;
    let h = bbox
        .extent()
        .component_div(&Vector3::new(nx as f64, ny as f64, nz as f64));
    for k in 0..=nz {
        for j in 0..=ny {
            for i in 0..=nx {
                let v = i + (nx + 1) * (j + (ny + 1) * k);
                for (axis, (c, n)) in [(i, nx), (j, ny), (k, nz)].into_iter().enumerate() {
                    let shift = fraction * h[axis] * signed();
                    if c != 0 && c != n {
                        mesh.vertices[v][axis] += shift;
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The bars' box of BENCHMARKS.md.
    fn bar_box() -> BoundingBox {
        BoundingBox {
            min: Vector3::new(0.0, 0.0, 0.0),
            max: Vector3::new(0.08, 0.08, 0.34),
        }
    }

    #[test]
    fn grid_counts_numbering_and_volumes() {
        let bbox = bar_box();
        let m = grid(&bbox, [3, 3, 13]);
        assert_eq!(m.num_tets(), 702);
        assert_eq!(m.num_vertices(), 224);
        // vertex (i, j, k) = (1, 2, 3)
        let v = m.vertices[1 + 4 * (2 + 4 * 3)];
        assert!((v - Vector3::new(0.08 / 3.0, 2.0 * 0.08 / 3.0, 3.0 * 0.34 / 13.0)).norm() < 1e-15);
        let vols = m.volumes();
        assert!(vols.iter().all(|&v| v > 0.0));
        let total: f64 = vols.iter().sum();
        assert!((total - 0.08 * 0.08 * 0.34).abs() < 1e-15);
        // every tet contains the cell diagonal v000 - v111
        for (c, chunk) in m.tets.chunks(6).enumerate() {
            let (i, rest) = (c % 3, c / 3);
            let (j, k) = (rest % 3, rest / 3);
            let v000 = i + 4 * (j + 4 * k);
            let v111 = (i + 1) + 4 * ((j + 1) + 4 * (k + 1));
            for t in chunk {
                assert!(t.contains(&v000) && t.contains(&v111));
            }
        }
    }

    /// A seeded sequence in [-1, 1) (xorshift64).
    fn sequence(seed: u64) -> impl FnMut() -> f64 {
        let mut state = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
        move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 11) as f64 / (1u64 << 52) as f64 - 1.0
        }
    }

    #[test]
    fn a_jittered_grid_keeps_its_box_its_volume_and_positive_tets() {
        let bbox = bar_box();
        let straight = grid(&bbox, [3, 3, 13]);
        let mut moved = straight.clone();
        jitter_grid(&mut moved, &bbox, [3, 3, 13], 0.5, &mut sequence(7));
        let volume = |m: &TetMesh| -> f64 {
            m.tets
                .iter()
                .map(|t| {
                    let [a, b, c, d] = t.map(|x| m.vertices[x]);
                    let v = signed_volume(&a, &b, &c, &d);
                    assert!(v > 0.0, "an inverted tet {t:?}");
                    v
                })
                .sum()
        };
        assert!((volume(&moved) - volume(&straight)).abs() < 1e-12 * volume(&straight));
        assert_eq!(moved.bounding_box(), straight.bounding_box());
        let interior_moves = moved
            .vertices
            .iter()
            .zip(&straight.vertices)
            .filter(|(a, b)| (*a - *b).norm() > 1e-3)
            .count();
        assert!(interior_moves > 50, "only {interior_moves} vertices moved");
        let mut again = straight.clone();
        jitter_grid(&mut again, &bbox, [3, 3, 13], 0.5, &mut sequence(7));
        assert_eq!(again.vertices, moved.vertices, "seeded");
    }
}
