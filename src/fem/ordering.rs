//! Fill-reducing orderings for the sparse Cholesky of a mesh's matrices.
//!
//! faer's default, approximate minimum degree (AMD), is a greedy local
//! rule: on 3D meshes its factor fills far more than a nested dissection
//! (George 1973), whose top separators are planes of nodes. Ours is
//! geometric: the node set is split at the median of its bounding box's
//! longest extent, the nodes of the smaller side that touch the other side
//! (a vertex separator of the node graph) are ordered last, and both
//! remainders are dissected the same way down to leaves of [`LEAF_NODES`]
//! nodes, kept in index order. It orders nodes, not DOFs: the DOFs of one
//! node (3 for the elasticity matrices) stay together, so the factor's
//! supernodes keep their 3x3 blocks.

use std::str::FromStr;

use faer::sparse::SymbolicSparseColMatRef;

/// Node sets at most this large are not dissected further.
pub const LEAF_NODES: usize = 48;

/// From this many unknowns on, [`FillOrdering::Auto`] chooses nested
/// dissection (below it AMD's factor is as small and the ordering cheaper).
pub const NESTED_DISSECTION_MIN_DIM: usize = 20_000;

/// The fill-reducing ordering of a symbolic analysis.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FillOrdering {
    /// faer's approximate minimum degree.
    Amd,
    /// Geometric nested dissection on the node coordinates ([`nested_dissection`]).
    NestedDissection,
    /// Nested dissection from [`NESTED_DISSECTION_MIN_DIM`] unknowns on, AMD below;
    /// the environment variable `HOMOGENIZER_ORDERING` (`amd`, `nd`, `auto`) overrides it.
    Auto,
}

impl FromStr for FillOrdering {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s.trim().to_ascii_lowercase().as_str() {
            "amd" => Ok(Self::Amd),
            "nd" | "nested-dissection" => Ok(Self::NestedDissection),
            "auto" => Ok(Self::Auto),
            other => Err(format!("unknown ordering {other:?} (amd, nd, auto)")),
        }
    }
}

impl FillOrdering {
    /// The concrete ordering for a matrix of `dim` unknowns: `Auto`
    /// resolved (by `HOMOGENIZER_ORDERING` when set and valid, else by size).
    pub fn resolve(self, dim: usize) -> Self {
        match self {
            Self::Auto => match std::env::var("HOMOGENIZER_ORDERING").ok().and_then(|s| s.parse().ok()) {
                Some(Self::Amd) => Self::Amd,
                Some(Self::NestedDissection) => Self::NestedDissection,
                _ if dim >= NESTED_DISSECTION_MIN_DIM => Self::NestedDissection,
                _ => Self::Amd,
            },
            concrete => concrete,
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Self::Amd => "amd",
            Self::NestedDissection => "nd",
            Self::Auto => "auto",
        }
    }
}

/// The node graph of a matrix whose unknowns come in blocks of `block`
/// consecutive DOFs per node: CSR adjacency (no self loops), sorted.
fn node_graph(a: SymbolicSparseColMatRef<'_, usize>, block: usize) -> (Vec<usize>, Vec<u32>) {
    let nodes = a.ncols() / block;
    let mut ptr = Vec::with_capacity(nodes + 1);
    let mut adj: Vec<u32> = Vec::with_capacity(a.compute_nnz() / (block * block) + nodes);
    let mut seen = vec![u32::MAX; nodes];
    ptr.push(0);
    for k in 0..nodes {
        let start = adj.len();
        for j in block * k..block * (k + 1) {
            for &r in a.row_idx_of_col_raw(j) {
                let node = r / block;
                if node != k && seen[node] != k as u32 {
                    seen[node] = k as u32;
                    adj.push(node as u32);
                }
            }
        }
        adj[start..].sort_unstable();
        ptr.push(adj.len());
    }
    (ptr, adj)
}

/// Geometric nested dissection of the symmetric pattern `a` (both
/// triangles stored) whose unknowns are `a.ncols() / coords.len()`
/// consecutive DOFs per node, node k at `coords[k]`. Returns the forward
/// permutation (position in the new order -> old unknown), faer's `perm_fwd`.
pub fn nested_dissection(a: SymbolicSparseColMatRef<'_, usize>, coords: &[[f64; 3]]) -> Vec<usize> {
    let n = a.ncols();
    assert_eq!(a.nrows(), n, "a square pattern");
    if coords.is_empty() {
        return Vec::new();
    }
    let block = n / coords.len();
    assert_eq!(
        block * coords.len(),
        n,
        "{n} unknowns is no whole number of DOFs for {} nodes",
        coords.len()
    );
    let (ptr, adj) = node_graph(a, block);
    let order = node_nested_dissection(&ptr, &adj, coords);
    order
        .iter()
        .flat_map(|&k| (0..block).map(move |d| block * k as usize + d))
        .collect()
}

/// Nested dissection of a node graph (CSR `ptr`/`adj`): the node order.
fn node_nested_dissection(ptr: &[usize], adj: &[u32], coords: &[[f64; 3]]) -> Vec<u32> {
    let mut nodes: Vec<u32> = (0..coords.len() as u32).collect();
    let mut side = vec![0u8; coords.len()];
    let mut out = Vec::with_capacity(coords.len());
    // explicit stack: (range of `nodes`, whether it is a separator to emit)
    enum Task {
        Dissect(Vec<u32>),
        Emit(Vec<u32>),
    }
    let mut stack = vec![Task::Dissect(std::mem::take(&mut nodes))];
    while let Some(task) = stack.pop() {
        let mut set = match task {
            Task::Emit(sep) => {
                out.extend(sep);
                continue;
            }
            Task::Dissect(set) => set,
        };
        match split(&mut set, ptr, adj, coords, &mut side) {
            None => {
                set.sort_unstable();
                out.extend(set);
            }
            Some((left, right, sep)) => {
                // popped in reverse: left first, then right, the separator last
                stack.push(Task::Emit(sep));
                stack.push(Task::Dissect(right));
                stack.push(Task::Dissect(left));
            }
        }
    }
    out
}

/// One bisection of `set`: (left, right, separator) with no edge between
/// left and right, or `None` for a leaf.
fn split(
    set: &mut [u32],
    ptr: &[usize],
    adj: &[u32],
    coords: &[[f64; 3]],
    side: &mut [u8],
) -> Option<(Vec<u32>, Vec<u32>, Vec<u32>)> {
    if set.len() <= LEAF_NODES {
        return None;
    }
    let (mut lo, mut hi) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
    for &v in set.iter() {
        for d in 0..3 {
            lo[d] = lo[d].min(coords[v as usize][d]);
            hi[d] = hi[d].max(coords[v as usize][d]);
        }
    }
    let axis = (0..3).max_by(|&a, &b| (hi[a] - lo[a]).total_cmp(&(hi[b] - lo[b])))?;
    if !(hi[axis] > lo[axis]) {
        return None;
    }
    let key = |v: u32| coords[v as usize][axis];
    set.sort_unstable_by(|&a, &b| key(a).total_cmp(&key(b)).then(a.cmp(&b)));
    // split where the coordinate changes, nearest the median: a plane of
    // equal coordinates stays on one side
    let half = set.len() / 2;
    let t = key(set[half]);
    let first = set.partition_point(|&v| key(v) < t);
    let past = set.partition_point(|&v| key(v) <= t);
    let cut = match (first, past) {
        (0, p) if p == set.len() => return None,
        (0, p) => p,
        (f, p) if p == set.len() => f,
        (f, p) => {
            if half - f <= p - half {
                f
            } else {
                p
            }
        }
    };
    let (left, right) = set.split_at(cut);
    left.iter().for_each(|&v| side[v as usize] = 1);
    right.iter().for_each(|&v| side[v as usize] = 2);
    let touches = |v: u32, other: u8| {
        adj[ptr[v as usize]..ptr[v as usize + 1]]
            .iter()
            .any(|&u| side[u as usize] == other)
    };
    let left_boundary = left.iter().filter(|&&v| touches(v, 2)).count();
    let right_boundary = right.iter().filter(|&&v| touches(v, 1)).count();
    // the smaller one-sided boundary is the separator
    let (sep_side, other) = if left_boundary <= right_boundary {
        (1, 2)
    } else {
        (2, 1)
    };
    let (mut l, mut r, mut sep) = (Vec::new(), Vec::new(), Vec::new());
    for &v in set.iter() {
        let s = side[v as usize];
        if s == sep_side && touches(v, other) {
            sep.push(v);
        } else if s == 1 {
            l.push(v);
        } else {
            r.push(v);
        }
    }
    set.iter().for_each(|&v| side[v as usize] = 0);
    sep.sort_unstable();
    Some((l, r, sep))
}

#[cfg(test)]
mod tests {
    use super::*;
    use faer::sparse::{SparseColMat, Triplet};

    /// A 3-DOF-per-node pattern of an nx x ny x nz grid of nodes with
    /// 26-neighbour coupling (like linear tets' blocks), both triangles.
    fn grid(dims: [usize; 3]) -> (SparseColMat<usize, f64>, Vec<[f64; 3]>) {
        let id = |x: usize, y: usize, z: usize| x + dims[0] * (y + dims[1] * z);
        let mut coords = Vec::new();
        let mut t = Vec::new();
        for z in 0..dims[2] {
            for y in 0..dims[1] {
                for x in 0..dims[0] {
                    coords.push([x as f64 * 0.1, y as f64 * 0.1, z as f64 * 0.1]);
                    let a = id(x, y, z);
                    for (dx, dy, dz) in [
                        (0, 0, 0),
                        (1, 0, 0),
                        (0, 1, 0),
                        (0, 0, 1),
                        (1, 1, 0),
                        (1, 0, 1),
                        (0, 1, 1),
                        (1, 1, 1),
                    ] {
                        let (bx, by, bz) = (x + dx, y + dy, z + dz);
                        if bx < dims[0] && by < dims[1] && bz < dims[2] {
                            let b = id(bx, by, bz);
                            for i in 0..3 {
                                for j in 0..3 {
                                    t.push(Triplet::new(3 * a + i, 3 * b + j, 1.0));
                                    t.push(Triplet::new(3 * b + j, 3 * a + i, 1.0));
                                }
                            }
                        }
                    }
                }
            }
        }
        let n = 3 * coords.len();
        (SparseColMat::try_new_from_triplets(n, n, &t).expect("pattern"), coords)
    }

    #[test]
    fn nested_dissection_is_a_node_blocked_permutation() {
        let (a, coords) = grid([7, 9, 23]);
        let perm = nested_dissection(a.symbolic(), &coords);
        let n = a.ncols();
        assert_eq!(perm.len(), n);
        let mut seen = vec![false; n];
        for &p in &perm {
            assert!(p < n && !seen[p], "{p} twice or out of range");
            seen[p] = true;
        }
        // each node's three DOFs consecutive, in axis order
        for c in perm.chunks(3) {
            assert_eq!((c[0] % 3, c[1], c[2]), (0, c[0] + 1, c[0] + 2));
        }
    }

    #[test]
    fn separators_separate() {
        let (a, coords) = grid([9, 8, 30]);
        let (ptr, adj) = node_graph(a.symbolic(), 3);
        let mut set: Vec<u32> = (0..coords.len() as u32).collect();
        let mut side = vec![0u8; coords.len()];
        // every level of the recursion down to the leaves
        let mut work = vec![std::mem::take(&mut set)];
        let mut splits = 0;
        while let Some(mut s) = work.pop() {
            let total = s.len();
            let Some((l, r, sep)) = split(&mut s, &ptr, &adj, &coords, &mut side) else {
                assert!(total <= LEAF_NODES || total == 0);
                continue;
            };
            splits += 1;
            assert_eq!(l.len() + r.len() + sep.len(), total);
            let mut is_left = vec![false; coords.len()];
            l.iter().for_each(|&v| is_left[v as usize] = true);
            for &v in &r {
                let nbrs = &adj[ptr[v as usize]..ptr[v as usize + 1]];
                assert!(
                    nbrs.iter().all(|&u| !is_left[u as usize]),
                    "edge across the separator at {v}"
                );
            }
            assert!(side.iter().all(|&s| s == 0), "labels reset");
            work.push(l);
            work.push(r);
        }
        assert!(splits > 10);
        // the top separator of a 9 x 8 x 30 grid is one plane of 72 nodes
        let mut top: Vec<u32> = (0..coords.len() as u32).collect();
        let (_, _, sep) = split(&mut top, &ptr, &adj, &coords, &mut side).expect("split");
        assert_eq!(sep.len(), 72);
    }

    #[test]
    fn ordering_names_parse() {
        assert_eq!("ND".parse::<FillOrdering>(), Ok(FillOrdering::NestedDissection));
        assert_eq!("amd".parse::<FillOrdering>(), Ok(FillOrdering::Amd));
        assert!("metis".parse::<FillOrdering>().is_err());
        assert_eq!(FillOrdering::Amd.resolve(1 << 30), FillOrdering::Amd);
    }
}
