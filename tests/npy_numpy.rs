//! `.npy` files interoperate with numpy both ways (the DESIGN contract: "readable by numpy").
//! Skips with a message when python3 + numpy are missing, unless VRPROPS_REQUIRE_TOOLS=1 (CI).

use std::process::Command;

fn numpy_available() -> bool {
    let ok = Command::new("python3")
        .args(["-c", "import numpy"])
        .output()
        .is_ok_and(|o| o.status.success());
    if !ok {
        let why = "skipped: needs python3 with numpy (run scripts/setup.sh)";
        assert!(std::env::var_os("VRPROPS_REQUIRE_TOOLS").is_none(), "{why}");
        eprintln!("{why}");
    }
    ok
}

#[test]
fn numpy_reads_ours_and_we_read_numpys() {
    if !numpy_available() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let ours = dir.path().join("ours.npy");
    let data: Vec<f32> = (0..2 * 5 * 3).map(|i| (i as f32).sin()).collect();
    vrprops::npy::write(&ours, &[2, 5, 3], &data).unwrap();
    let theirs = dir.path().join("theirs.npy");
    let script = format!(
        "import numpy as np\na = np.load({ours:?})\nassert a.shape == (2, 5, 3) and a.dtype == np.float32, (a.shape, a.dtype)\nassert np.allclose(a.ravel(), np.sin(np.arange(30)), atol=1e-6)\nnp.save({theirs:?}, (np.arange(24, dtype=np.float32) * 0.25).reshape(4, 3, 2))\nprint('ok')",
        ours = ours.to_str().unwrap(),
        theirs = theirs.to_str().unwrap()
    );
    let out = Command::new("python3")
        .args(["-c", &script])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let a = vrprops::npy::read(&theirs).unwrap();
    assert_eq!(a.shape, vec![4, 3, 2]);
    assert_eq!(a.data, (0..24).map(|i| i as f32 * 0.25).collect::<Vec<_>>());
}
