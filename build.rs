//! With the `realsense` feature, records librealsense's library folder (from pkg-config) as a
//! run path of every binary this package links, so tests, the CLI and the cdylib find the
//! library without LD_LIBRARY_PATH (a system-wide librealsense is found either way).
fn main() {
    println!("cargo:rerun-if-env-changed=PKG_CONFIG_PATH");
    println!("cargo:rerun-if-changed=build.rs");
    if std::env::var_os("CARGO_FEATURE_REALSENSE").is_none() {
        return;
    }
    let out = std::process::Command::new("pkg-config")
        .args(["--variable=libdir", "realsense2"])
        .output();
    if let Ok(o) = out {
        let dir = String::from_utf8_lossy(&o.stdout).trim().to_string();
        if o.status.success() && !dir.is_empty() {
            println!("cargo:rustc-link-arg=-Wl,-rpath,{dir}");
        }
    }
}
