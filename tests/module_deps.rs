//! The crate's layering: `prop` (the package contract) needs nothing from `track` (the run
//! time that loads it), and `capture` needs nothing from `ffi` (the C API over it). Checked over
//! the code lines (comments aside) of every file of each module: a `crate::<module>` path or a
//! `use crate::<module>` there is a dependency.

use std::path::{Path, PathBuf};

fn files_of(module: &str) -> Vec<PathBuf> {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let mut out = Vec::new();
    let single = src.join(format!("{module}.rs"));
    if single.is_file() {
        out.push(single);
    }
    let mut dirs = vec![src.join(module)];
    while let Some(d) = dirs.pop() {
        let Ok(rd) = std::fs::read_dir(&d) else {
            continue;
        };
        for e in rd.flatten() {
            let p = e.path();
            if p.is_dir() {
                dirs.push(p);
            } else if p.extension().is_some_and(|x| x == "rs") {
                out.push(p);
            }
        }
    }
    out.sort();
    out
}

/// `(file, line number, line)` of each code line of `module` that names `crate::<target>`.
fn uses(module: &str, target: &str) -> Vec<(PathBuf, usize, String)> {
    let files = files_of(module);
    assert!(!files.is_empty(), "no source files for module {module}");
    let needle = format!("crate::{target}");
    let mut hits = Vec::new();
    for f in files {
        let text = std::fs::read_to_string(&f).unwrap();
        for (i, line) in text.lines().enumerate() {
            let code = line.split("//").next().unwrap_or("");
            let names_it = code.match_indices(&needle).any(|(at, _)| {
                let rest = &code[at + needle.len()..];
                rest.is_empty() || rest.starts_with("::") || rest.starts_with([';', ',', '}', ' '])
            });
            if names_it {
                hits.push((f.clone(), i + 1, line.trim().to_string()));
            }
        }
    }
    hits
}

#[test]
fn prop_does_not_depend_on_track_nor_capture_on_ffi() {
    // The scan sees dependencies where they exist.
    assert!(!uses("track", "prop").is_empty(), "track must use prop");
    assert!(!uses("ffi", "capture").is_empty(), "ffi must use capture");
    for (from, to) in [("prop", "track"), ("capture", "ffi")] {
        let hits = uses(from, to);
        assert!(
            hits.is_empty(),
            "`{from}` must not depend on `{to}` ({to} depends on {from}): {hits:#?}"
        );
    }
}
