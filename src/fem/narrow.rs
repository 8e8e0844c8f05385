//! K0 with 32-bit row indices while nothing but products need it (the
//! fine stage's Lanczos run: at 1M fine tets 88 MiB fewer than `usize`'s).
//! The values move, in place and order; products with the narrow matrix
//! add the same terms in the same order as the wide one's.

use faer::sparse::{SparseColMat, SymbolicSparseColMat};

use super::assembly::SymmetricSparse;

/// A [`SymmetricSparse`] with `u32` column pointers and row indices.
pub type NarrowSparse = SparseColMat<u32, f64>;

/// `a` with `u32` indices (`None` where its entries or size do not fit),
/// `a` left a 0 x 0 matrix.
pub fn narrow(a: &mut SymmetricSparse) -> Option<NarrowSparse> {
    let fits = |x: usize| u32::try_from(x).is_ok();
    if !fits(a.val().len()) || !fits(a.nrows()) || !fits(a.ncols()) {
        return None;
    }
    let (symbolic, values) = std::mem::replace(a, empty()).into_parts();
    let (nrows, ncols, col_ptr, col_nnz, row_idx) = symbolic.into_parts();
    let cast = |v: Vec<usize>| v.into_iter().map(|x| x as u32).collect::<Vec<u32>>();
    let col_nnz = col_nnz.map(cast);
    let (col_ptr, row_idx) = (cast(col_ptr), cast(row_idx));
    let symbolic = SymbolicSparseColMat::new_checked(nrows, ncols, col_ptr, col_nnz, row_idx);
    Some(SparseColMat::new(symbolic, values))
}

/// [`narrow`] undone: the same matrix with `usize` indices.
pub fn widen(a: NarrowSparse) -> SymmetricSparse {
    let (symbolic, values) = a.into_parts();
    let (nrows, ncols, col_ptr, col_nnz, row_idx) = symbolic.into_parts();
    let cast = |v: Vec<u32>| v.into_iter().map(|x| x as usize).collect::<Vec<usize>>();
    let col_nnz = col_nnz.map(cast);
    let (col_ptr, row_idx) = (cast(col_ptr), cast(row_idx));
    let symbolic = SymbolicSparseColMat::new_checked(nrows, ncols, col_ptr, col_nnz, row_idx);
    SparseColMat::new(symbolic, values)
}

/// `y = A x`, [`super::sym_matvec`]'s loop (the same terms in the same
/// order as with `a`'s wide indices).
pub fn narrow_matvec(a: &NarrowSparse, x: &[f64], y: &mut [f64]) {
    super::assembly::matvec_of(a, x, y);
}

fn empty() -> SymmetricSparse {
    SparseColMat::new(
        SymbolicSparseColMat::new_checked(0, 0, vec![0], None, Vec::new()),
        Vec::new(),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use faer::sparse::Triplet;

    #[test]
    fn narrow_and_widen_keep_the_matrix() {
        let entries = [(0, 0, 2.0), (1, 0, -1.0), (0, 1, -1.0), (1, 1, 3.0), (2, 2, 0.5)];
        let triplets: Vec<_> = entries.iter().map(|&(i, j, v)| Triplet::new(i, j, v)).collect();
        let a = SymmetricSparse::try_new_from_triplets(3, 3, &triplets).expect("matrix");
        let mut b = a.clone();
        let n = narrow(&mut b).expect("fits");
        assert_eq!(b.nrows(), 0);
        assert_eq!(n.val(), a.val());
        let x = [0.3, -1.7, 2.9];
        let (mut y, mut z) = ([0.0; 3], [0.0; 3]);
        narrow_matvec(&n, &x, &mut y);
        crate::fem::sym_matvec(&a, &x, &mut z);
        assert_eq!(y.map(f64::to_bits), z.map(f64::to_bits));
        let w = widen(n);
        assert_eq!(w.symbolic().col_ptr(), a.symbolic().col_ptr());
        assert_eq!(w.symbolic().row_idx(), a.symbolic().row_idx());
        assert_eq!(w.val(), a.val());
    }
}
