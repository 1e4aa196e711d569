//! PCA blendshapes: exactness against a dense SVD on data of known low-rank structure, and
//! reconstruction of held-out FEM samples of the sponge.

use nalgebra::DMatrix;
use rand_chacha::rand_core::{RngCore, SeedableRng};
use vrprops::align::{align_set, Reference};
use vrprops::blendshape::{fit, model_mesh, pair_weights, PcaOptions};
use vrprops::fem::batch::{mesh_hash, run_random, RandomConfig};
use vrprops::fem::random::Intensity;
use vrprops::fem::{Material, SolveOptions};
use vrprops::mesh::{demo::DemoObject, read_gltf_bytes, write_glb_bytes, NoResources};

#[test]
fn randomised_pca_matches_a_dense_svd() {
    let (k, d, rank) = (150usize, 240usize, 4usize);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
    let mut g = || ((rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0;
    let basis = DMatrix::<f64>::from_fn(d, rank, |_, _| g()).qr().q();
    let scales = [5.0, 3.0, 2.0, 1.0];
    let coeff = DMatrix::<f64>::from_fn(k, rank, |_, j| g() * scales[j]);
    let noise = DMatrix::<f64>::from_fn(k, d, |_, _| g() * 0.01);
    let offset = DMatrix::<f64>::from_fn(1, d, |_, j| j as f64 * 1e-3);
    let x = coeff * basis.transpose() + noise + DMatrix::from_fn(k, d, |_, j| offset[(0, j)]);
    let data: Vec<f32> = (0..k)
        .flat_map(|i| (0..d).map(move |j| (i, j)))
        .map(|(i, j)| x[(i, j)] as f32)
        .collect();
    let pca = fit(
        &mut data.clone(),
        k,
        d,
        &PcaOptions {
            variance: 0.999,
            max_components: 8,
            held_out: 0.0,
            ..Default::default()
        },
    )
    .unwrap();
    // Dense reference on the same f32 data.
    let xf = DMatrix::<f64>::from_fn(k, d, |i, j| data[i * d + j] as f64);
    let mean = xf.row_mean();
    let xc = DMatrix::<f64>::from_fn(k, d, |i, j| xf[(i, j)] - mean[j]);
    let svd = xc.clone().svd(false, true);
    let total: f64 = xc.iter().map(|v| v * v).sum();
    let mut sv: Vec<(f64, usize)> = svd
        .singular_values
        .iter()
        .copied()
        .enumerate()
        .map(|(i, s)| (s, i))
        .collect();
    sv.sort_by(|a, b| b.0.total_cmp(&a.0));
    let vt = svd.v_t.unwrap();
    assert!(
        pca.components.len() >= rank,
        "kept {}",
        pca.components.len()
    );
    for (c, comp) in pca.components.iter().enumerate().take(rank) {
        let ratio = sv[c].0 * sv[c].0 / total;
        assert!(
            (pca.explained_variance_ratio[c] - ratio).abs() < 1e-4,
            "component {c}: {} vs {ratio}",
            pca.explained_variance_ratio[c]
        );
        let dot: f64 = comp
            .iter()
            .zip(vt.row(sv[c].1).iter())
            .map(|(a, b)| a * b)
            .sum();
        let angle = dot.abs().min(1.0).acos();
        assert!(
            angle < 1e-3,
            "component {c} is {angle} rad off the dense one"
        );
    }
    // The subspace as a whole: sin of the largest principal angle = |(I - A A^T) B|_2.
    let a = DMatrix::<f64>::from_fn(d, rank, |i, j| pca.components[j][i]);
    let b = DMatrix::<f64>::from_fn(d, rank, |i, j| vt[(sv[j].1, i)]);
    let residual = &b - &a * (a.transpose() * &b);
    let largest = residual
        .svd(false, false)
        .singular_values
        .max()
        .min(1.0)
        .asin();
    eprintln!("largest principal angle to the dense SVD: {largest:.2e} rad");
    assert!(largest < 1e-3, "largest principal angle {largest} rad");
    let sigma0 = sv[0].0 / ((k - 1) as f64).sqrt();
    assert!((pca.sigma[0] - sigma0).abs() / sigma0 < 1e-6);
    assert_eq!(pair_weights(1.0), (0.5, 0.0));
    assert_eq!(pair_weights(-3.0), (0.0, 1.0));
}

#[test]
fn sponge_fem_samples_reconstruct_and_export() {
    let m = DemoObject::Sponge.mesh();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("d.npy");
    let cfg = RandomConfig {
        count: 40,
        seed: 4,
        resolution: 8,
        material: Material {
            young: 5e4,
            poisson: 0.4,
        },
        intensity: Intensity::default(),
        solver: SolveOptions {
            load_steps: 2,
            tolerance: 1e-4,
            ..Default::default()
        },
        positions: m.positions.len(),
        mesh_hash: mesh_hash(&m),
    };
    run_random(&m, &cfg, &out, false, &|_, _| {}).unwrap();
    let set = vrprops::npy::read(&out).unwrap();
    let rest: Vec<nalgebra::Vector3<f64>> = m.positions.iter().map(|p| p.cast()).collect();
    let (aligned, _) = align_set(&set.data, m.positions.len(), &rest, Reference::Rest).unwrap();
    let d = 3 * m.positions.len();
    let pca = fit(
        &mut aligned.clone(),
        40,
        d,
        &PcaOptions {
            held_out: 0.2,
            ..Default::default()
        },
    )
    .unwrap();
    // Mean displacement from the mean shape, for scale.
    let spread = (pca.total_variance / m.positions.len() as f64).sqrt();
    eprintln!(
        "sponge: {} components keep {:.3} of the variance; RMS train {:.3} mm, held-out {:.3} mm (RMS spread {:.3} mm)",
        pca.components.len(), pca.variance_kept, 1000.0 * pca.train_rms, 1000.0 * pca.held_out_rms, 1000.0 * spread
    );
    assert!(pca.variance_kept >= 0.9);
    assert!(
        pca.held_out_rms.is_finite() && pca.held_out_rms < spread,
        "the model explains unseen samples better than the mean alone"
    );
    let model = model_mesh(&m, &pca).unwrap();
    let names: Vec<&str> = model
        .morph_targets
        .iter()
        .map(|t| t.name.as_str())
        .collect();
    assert_eq!(names[..2], ["pc1+", "pc1-"]);
    let back = read_gltf_bytes(
        &write_glb_bytes(&model).unwrap(),
        std::path::Path::new("m.glb"),
        &NoResources,
    )
    .unwrap()
    .mesh;
    assert_eq!(back, model);
}
