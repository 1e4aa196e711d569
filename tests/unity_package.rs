//! scripts/unity-package.sh: the UPM tarball, unpacked as Unity unpacks a `file:` tarball
//! dependency into a project's Library/PackageCache, with every file where Unity expects it,
//! every asset with a valid `.meta` (unique GUIDs, plugins enabled for the Linux editor and
//! player only), and the Linux plugins finding each other beside themselves, not through the
//! build machine's paths.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The debug cdylib of this test run (target/<profile>/), as tests/bindings.rs finds it.
fn library() -> PathBuf {
    let exe = std::env::current_exe().unwrap();
    let dir = exe.parent().and_then(Path::parent).unwrap().to_path_buf();
    let so = dir.join("libvrprops.so");
    assert!(
        so.is_file(),
        "{} is missing: build it with `cargo build --lib` (scripts/test.sh does)",
        so.display()
    );
    so
}

fn have(tool: &str) -> bool {
    Command::new("sh")
        .args(["-c", &format!("command -v {tool}")])
        .output()
        .is_ok_and(|o| o.status.success())
}

fn files(dir: &Path, out: &mut Vec<PathBuf>) {
    for e in std::fs::read_dir(dir).unwrap().flatten() {
        let p = e.path();
        out.push(p.clone());
        if p.is_dir() {
            files(&p, out);
        }
    }
}

/// The `guid:` of a .meta file.
fn guid(meta: &str) -> Option<String> {
    meta.lines()
        .find_map(|l| l.strip_prefix("guid: "))
        .map(|g| g.trim().to_string())
}

#[test]
fn the_package_tarball_installs_into_a_project_with_its_linux_plugins() {
    if !have("patchelf") {
        assert!(
            std::env::var_os("VRPROPS_REQUIRE_TOOLS").is_none(),
            "patchelf is missing (scripts/setup.sh installs it)"
        );
        eprintln!("skipped: patchelf is missing (scripts/setup.sh installs it)");
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let tgz = tmp.path().join("vrprops.tgz");
    // Stand-ins for the plugins the release workflow builds on Windows and macOS.
    let extra = tmp.path().join("extra");
    for f in [
        "Windows/x86_64/vrprops.dll",
        "Windows/x86_64/onnxruntime.dll",
        "macOS/libvrprops.dylib",
    ] {
        std::fs::create_dir_all(extra.join(f).parent().unwrap()).unwrap();
        std::fs::write(extra.join(f), b"built elsewhere").unwrap();
    }
    let out = Command::new("bash")
        .arg(root().join("scripts/unity-package.sh"))
        .arg("--extra")
        .arg(&extra)
        .arg("--lib")
        .arg(library())
        .arg("-o")
        .arg(&tgz)
        .current_dir(root())
        .output()
        .unwrap();
    let listing = String::from_utf8_lossy(&out.stdout);
    eprintln!("{listing}{}", String::from_utf8_lossy(&out.stderr));
    assert!(out.status.success(), "scripts/unity-package.sh failed");

    // A project that depends on the tarball, unpacked as Unity does (the tarball's package/).
    let project = tmp.path().join("Project");
    std::fs::create_dir_all(project.join("Packages")).unwrap();
    std::fs::write(
        project.join("Packages/manifest.json"),
        "{\"dependencies\": {\"com.vrprops.tracking\": \"file:../../vrprops.tgz\"}}\n",
    )
    .unwrap();
    let cache = project.join("Library/PackageCache/com.vrprops.tracking@file");
    std::fs::create_dir_all(&cache).unwrap();
    let st = Command::new("tar")
        .arg("-xzf")
        .arg(&tgz)
        .arg("-C")
        .arg(&cache)
        .arg("--strip-components=1")
        .status()
        .unwrap();
    assert!(st.success());
    let manifest: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(cache.join("package.json")).unwrap())
            .unwrap();
    assert_eq!(manifest["name"], "com.vrprops.tracking");
    assert!(
        manifest
            .get("dependencies")
            .is_none_or(|d| d.as_object().is_some_and(|m| m.is_empty())),
        "the package needs no other package"
    );
    for f in [
        "Runtime/VrProps.Runtime.asmdef",
        "Editor/VrProps.Editor.asmdef",
        "Runtime/NativeMethods.g.cs",
        "Runtime/Components/TrackedProp.cs",
        "Runtime/Components/PropObject.cs",
        "Runtime/Components/CameraCalibration.cs",
        "Third Party Notices.md",
        "Documentation~/index.md",
        "Documentation~/images/calibration.svg",
        "Plugins/Linux/x86_64/libvrprops.so",
        "Plugins/Linux/x86_64/libonnxruntime.so",
    ] {
        assert!(cache.join(f).is_file(), "{f} is not in the package");
    }

    // Every asset Unity imports has a .meta, every .meta an asset, GUIDs unique.
    let mut all = Vec::new();
    files(&cache, &mut all);
    let mut guids: BTreeMap<String, PathBuf> = BTreeMap::new();
    for p in &all {
        let rel = p.strip_prefix(&cache).unwrap();
        // Unity imports neither `~` folders nor dot files.
        let hidden = rel.components().any(|c| {
            let c = c.as_os_str().to_string_lossy();
            c.ends_with('~') || c.starts_with('.')
        });
        let name = rel.to_string_lossy();
        if hidden {
            continue;
        }
        if let Some(asset) = name.strip_suffix(".meta") {
            assert!(cache.join(asset).exists(), "{name} has no asset");
            let g = guid(&std::fs::read_to_string(p).unwrap())
                .unwrap_or_else(|| panic!("{name} has no guid"));
            assert_eq!(g.len(), 32, "{name}: guid {g}");
            if let Some(first) = guids.insert(g.clone(), rel.to_path_buf()) {
                panic!("{name} and {} share the guid {g}", first.display());
            }
        } else {
            assert!(
                cache.join(format!("{name}.meta")).is_file(),
                "{name} has no .meta: Unity would make one in the read-only package cache"
            );
        }
    }

    // The Linux plugins: enabled for the Linux editor and player only, found beside each other.
    let plug = cache.join("Plugins/Linux/x86_64");
    let mut linked = Vec::new();
    for e in std::fs::read_dir(&plug).unwrap().flatten() {
        let name = e.file_name().to_string_lossy().to_string();
        if name.ends_with(".meta") {
            continue;
        }
        let meta = std::fs::read_to_string(plug.join(format!("{name}.meta"))).unwrap();
        assert!(meta.contains("PluginImporter:"), "{name}: not a plugin");
        for want in [
            "Exclude Linux64: 0",
            "Exclude Win: 1",
            "Exclude Win64: 1",
            "Exclude OSXUniversal: 1",
            "OS: Linux",
        ] {
            assert!(meta.contains(want), "{name}.meta lacks '{want}'");
        }
        linked.push(name);
    }
    let readelf = |f: &Path| {
        String::from_utf8_lossy(
            &Command::new("readelf")
                .arg("-d")
                .arg(f)
                .output()
                .unwrap()
                .stdout,
        )
        .to_string()
    };
    let dynamic = readelf(&plug.join("libvrprops.so"));
    assert!(
        dynamic.contains("[$ORIGIN]"),
        "libvrprops.so's run path is not $ORIGIN:\n{dynamic}"
    );
    assert!(
        !dynamic.contains(&root().display().to_string()),
        "libvrprops.so still names the build machine's folders"
    );
    // Nothing the plugin needs is missing with only the package's folder to look in.
    let ldd = Command::new("ldd")
        .arg(plug.join("libvrprops.so"))
        .env_remove("LD_LIBRARY_PATH")
        .output()
        .unwrap();
    let ldd = String::from_utf8_lossy(&ldd.stdout);
    assert!(!ldd.contains("not found"), "unresolved libraries:\n{ldd}");
    if dynamic.contains("librealsense2") {
        assert!(
            linked.iter().any(|n| n.starts_with("librealsense2")),
            "the plugin links librealsense but the package lacks it"
        );
        assert!(
            ldd.lines()
                .any(|l| l.contains("librealsense2") && l.contains(&plug.display().to_string())),
            "librealsense resolves outside the package:\n{ldd}"
        );
    }
    eprintln!("plugins: {linked:?}");

    // The other platforms' plugins: their own OS and CPU, nothing else.
    for (f, wants) in [
        (
            "Plugins/Windows/x86_64/vrprops.dll",
            [
                "OS: Windows",
                "Exclude Win64: 0",
                "Exclude Linux64: 1",
                "CPU: x86_64",
            ],
        ),
        (
            "Plugins/Windows/x86_64/onnxruntime.dll",
            [
                "OS: Windows",
                "Exclude Win64: 0",
                "Exclude Linux64: 1",
                "CPU: x86_64",
            ],
        ),
        (
            "Plugins/macOS/libvrprops.dylib",
            [
                "OS: OSX",
                "Exclude OSXUniversal: 0",
                "Exclude Linux64: 1",
                "Exclude Win64: 1",
            ],
        ),
    ] {
        let meta = std::fs::read_to_string(cache.join(format!("{f}.meta"))).unwrap();
        for w in wants {
            assert!(meta.contains(w), "{f}.meta lacks '{w}'");
        }
    }
}
