//! The trilinear hexahedron (8 nodes) on a box of sides `h = (hx, hy, hz)`, and its stiffness.
//!
//! Local node `a = i + 2j + 4k` sits at `(i hx, j hy, k hz)` from the cell's minimum corner.
//! Voigt strain order `[xx, yy, zz, xy, yz, zx]` with engineering shears.
//!
//! Locking: the shear (mu) part is integrated with 2x2x2 Gauss points, the volumetric (lambda)
//! part with one point at the centre (selective reduced integration). The one-point volumetric
//! constraint per element is what keeps Poisson ratios up to 0.49 from locking (the Q1/P0
//! element), while the fully integrated shear part leaves no hourglass modes.
//!
//! Bending: a plain trilinear hex cannot bend without shearing (its edges stay straight, so a
//! linear axial strain across it comes with a parasitic shear strain), which makes a beam a few
//! cells thick 5-30% too stiff ("shear locking"). The shear part therefore carries Wilson's
//! nine incompatible modes `(1 - xi_k^2)` per displacement component (Wilson-Taylor's QM6,
//! exact in pure bending of box elements and passing the patch test on boxes), condensed out
//! of the element once: `K = K_cc - K_ci K_ii^-1 K_ic`. Their gradients vanish at the centre, so
//! the one-point volumetric part does not see them.

use nalgebra::{Matrix3, SMatrix, Vector3};

/// A 24x24 element stiffness (rows and columns: node-major, xyz-minor).
pub type Ke = SMatrix<f64, 24, 24>;

/// Offsets of the 8 nodes in units of `h`.
pub const CORNERS: [[u32; 3]; 8] = [
    [0, 0, 0],
    [1, 0, 0],
    [0, 1, 0],
    [1, 1, 0],
    [0, 0, 1],
    [1, 0, 1],
    [0, 1, 1],
    [1, 1, 1],
];

/// Lame parameters `(lambda, mu)` of Young's modulus `e` (Pa) and Poisson ratio `nu`.
pub fn lame(e: f64, nu: f64) -> (f64, f64) {
    (
        e * nu / ((1.0 + nu) * (1.0 - 2.0 * nu)),
        e / (2.0 * (1.0 + nu)),
    )
}

/// Shape-function gradients (per metre) at local coordinates `t` in `[0, 1]^3` of a box of
/// sides `h` (metres).
pub fn gradients(t: [f64; 3], h: &Vector3<f64>) -> [Vector3<f64>; 8] {
    std::array::from_fn(|a| {
        let c = CORNERS[a];
        let f = |k: usize| if c[k] == 1 { t[k] } else { 1.0 - t[k] };
        let d = |k: usize| if c[k] == 1 { 1.0 } else { -1.0 };
        Vector3::new(
            d(0) * f(1) * f(2) / h.x,
            f(0) * d(1) * f(2) / h.y,
            f(0) * f(1) * d(2) / h.z,
        )
    })
}

/// Gradients (per metre) of the three incompatible bubble modes `1 - xi_k^2` (`xi = 2t - 1`) at
/// local coordinates `t` of a box of sides `h`.
fn bubble_gradients(t: [f64; 3], h: &Vector3<f64>) -> [Vector3<f64>; 3] {
    std::array::from_fn(|k| {
        let mut g = Vector3::zeros();
        g[k] = -4.0 * (2.0 * t[k] - 1.0) / h[k];
        g
    })
}

/// Trilinear weights of the 8 nodes at local coordinates `t` in `[0, 1]^3`.
pub fn weights(t: [f64; 3]) -> [f64; 8] {
    std::array::from_fn(|a| {
        let c = CORNERS[a];
        (0..3)
            .map(|k| if c[k] == 1 { t[k] } else { 1.0 - t[k] })
            .product()
    })
}

fn b_matrix<const N: usize, const C: usize>(g: &[Vector3<f64>; N]) -> SMatrix<f64, 6, C> {
    let mut b = SMatrix::<f64, 6, C>::zeros();
    for (a, ga) in g.iter().enumerate() {
        let c = 3 * a;
        b[(0, c)] = ga.x;
        b[(1, c + 1)] = ga.y;
        b[(2, c + 2)] = ga.z;
        b[(3, c)] = ga.y;
        b[(3, c + 1)] = ga.x;
        b[(4, c + 1)] = ga.z;
        b[(4, c + 2)] = ga.y;
        b[(5, c)] = ga.z;
        b[(5, c + 2)] = ga.x;
    }
    b
}

/// The stiffness of one box of sides `h` (m) for Lame parameters `lambda`, `mu` (Pa).
pub fn stiffness(h: &Vector3<f64>, lambda: f64, mu: f64) -> Ke {
    let mut k = Ke::zeros();
    // Shear part with the incompatible modes: [compatible | internal] blocks.
    let mut k_ci = SMatrix::<f64, 24, 9>::zeros();
    let mut k_ii = SMatrix::<f64, 9, 9>::zeros();
    let q = [0.5 - 0.5 / 3f64.sqrt(), 0.5 + 0.5 / 3f64.sqrt()];
    let vol = h.x * h.y * h.z;
    let w = vol / 8.0;
    let d_mu =
        SMatrix::<f64, 6, 6>::from_diagonal(&nalgebra::Vector6::new(2.0, 2.0, 2.0, 1.0, 1.0, 1.0))
            * mu;
    for &x in &q {
        for &y in &q {
            for &z in &q {
                let b: SMatrix<f64, 6, 24> = b_matrix(&gradients([x, y, z], h));
                let bi: SMatrix<f64, 6, 9> = b_matrix(&bubble_gradients([x, y, z], h));
                k += b.transpose() * d_mu * b * w;
                k_ci += b.transpose() * d_mu * bi * w;
                k_ii += bi.transpose() * d_mu * bi * w;
            }
        }
    }
    // K_ii is positive definite (the modes' strains are independent at the Gauss points).
    if let Some(inv) = k_ii.try_inverse() {
        k -= k_ci * inv * k_ci.transpose();
    }
    let b: SMatrix<f64, 6, 24> = b_matrix(&gradients([0.5; 3], h));
    let m = nalgebra::Vector6::new(1.0, 1.0, 1.0, 0.0, 0.0, 0.0);
    let bm = b.transpose() * m; // 24-vector: divergence operator
    k += bm * bm.transpose() * (lambda * vol);
    // Exact symmetry (the condensation leaves rounding-level asymmetry).
    (k + k.transpose()) * 0.5
}

/// The rotation of an element's deformation: the polar factor of the deformation gradient at
/// its centre (proper, via SVD). `x` are the current node positions, `h` the rest sides.
pub fn rotation(x: &[Vector3<f64>; 8], h: &Vector3<f64>) -> Matrix3<f64> {
    let g = gradients([0.5; 3], h);
    let mut f = Matrix3::zeros();
    for a in 0..8 {
        f += x[a] * g[a].transpose();
    }
    let svd = f.svd(true, true);
    let (Some(mut u), Some(v_t)) = (svd.u, svd.v_t) else {
        return Matrix3::identity();
    };
    if (u * v_t).determinant() < 0.0 {
        let mut col = u.column_mut(2);
        col *= -1.0;
    }
    u * v_t
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stiffness_is_symmetric_with_six_rigid_modes() {
        let (l, m) = lame(1e5, 0.3);
        for h in [Vector3::repeat(0.01), Vector3::new(0.01, 0.007, 0.012)] {
            let k = stiffness(&h, l, m);
            assert!((k - k.transpose()).abs().max() < 1e-9 * k.abs().max());
            let eig = k.symmetric_eigen();
            let mut ev: Vec<f64> = eig.eigenvalues.iter().copied().collect();
            ev.sort_by(|a, b| a.partial_cmp(b).unwrap());
            let scale = ev[23];
            assert!(
                ev[..6].iter().all(|e| e.abs() < 1e-9 * scale),
                "{:?}",
                &ev[..7]
            );
            assert!(
                ev[6] > 1e-4 * scale,
                "no hourglass (spurious zero-energy) modes: {}",
                ev[6] / scale
            );
        }
    }

    #[test]
    fn rotation_of_a_rotated_cube_is_exact() {
        let h = Vector3::new(0.02, 0.015, 0.025);
        let r = nalgebra::Rotation3::from_euler_angles(0.3, -1.1, 2.0).into_inner();
        let x: [Vector3<f64>; 8] = std::array::from_fn(|a| {
            r * Vector3::from(CORNERS[a].map(|c| c as f64)).component_mul(&h)
                + Vector3::new(1.0, 2.0, 3.0)
        });
        assert!((rotation(&x, &h) - r).abs().max() < 1e-12);
        let w = weights([0.25, 0.5, 1.0]);
        assert!((w.iter().sum::<f64>() - 1.0).abs() < 1e-15);
    }
}
