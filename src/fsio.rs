//! File-system helpers shared by the stages.

use std::io::Write;
use std::path::Path;

/// Writes `bytes` to `path` atomically: a temporary file in the same folder, flushed and synced,
/// then renamed over `path`. A crash leaves either the old file or the new one, never a part.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    write_atomic_with(path, |f| f.write_all(bytes))
}

/// Like [`write_atomic`], with the content streamed by `write` into a buffered writer.
pub fn write_atomic_with(
    path: &Path,
    write: impl FnOnce(&mut dyn Write) -> std::io::Result<()>,
) -> std::io::Result<()> {
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    let name = path
        .file_name()
        .ok_or_else(|| std::io::Error::new(std::io::ErrorKind::InvalidInput, "no file name"))?;
    let name = name.to_string_lossy();
    remove_dead_temporaries(dir, &name);
    let tmp = dir.join(format!(".{name}.tmp-{}", std::process::id()));
    let result = (|| {
        let f = std::fs::File::create(&tmp)?;
        let mut b = std::io::BufWriter::with_capacity(1 << 20, f);
        write(&mut b)?;
        let f = b.into_inner().map_err(|e| e.into_error())?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

/// Removes `.NAME.tmp-PID` files of processes that no longer run (a killed write's); those of
/// live processes (a concurrent writer) are left. Best effort: where the process table cannot
/// be read (no `/proc`), nothing is removed.
fn remove_dead_temporaries(dir: &Path, name: &str) {
    let prefix = format!(".{name}.tmp-");
    let proc_fs = Path::new("/proc/self").exists();
    let Ok(rd) = std::fs::read_dir(dir) else {
        return;
    };
    for e in rd.flatten() {
        let n = e.file_name();
        let Some(pid) = n.to_str().and_then(|n| n.strip_prefix(&prefix)) else {
            continue;
        };
        let dead = pid.parse::<u32>().is_ok_and(|p| {
            p != std::process::id() && proc_fs && !Path::new("/proc").join(p.to_string()).exists()
        });
        if dead {
            let _ = std::fs::remove_file(e.path());
        }
    }
}

/// Writes the folder `dir` as a whole: `files` (name, bytes) go into a temporary sibling
/// `.NAME.tmp-PID`, which then replaces `dir` by renames; entries of an old `dir` that are not
/// among `files` (a report folder, say) are moved into the new one. A kill at any moment leaves
/// the old folder, the new one, or (between the two renames) none, never a mix; temporaries
/// left by a kill are removed by the next call.
pub fn write_dir_atomic(dir: &Path, files: &[(&str, &[u8])]) -> std::io::Result<()> {
    let parent = match dir.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    let name = dir
        .file_name()
        .ok_or_else(|| std::io::Error::new(std::io::ErrorKind::InvalidInput, "no folder name"))?
        .to_string_lossy()
        .to_string();
    std::fs::create_dir_all(parent)?;
    remove_stale_siblings(parent, &name)?;
    let pid = std::process::id();
    let tmp = parent.join(format!(".{name}.tmp-{pid}"));
    std::fs::create_dir(&tmp)?;
    for (file, bytes) in files {
        let mut f = std::fs::File::create(tmp.join(file))?;
        f.write_all(bytes)?;
        f.sync_all()?;
    }
    if dir.exists() {
        for e in std::fs::read_dir(dir)? {
            let e = e?;
            let n = e.file_name();
            if !files.iter().any(|(f, _)| std::ffi::OsStr::new(f) == n) {
                std::fs::rename(e.path(), tmp.join(&n))?;
            }
        }
        let old = parent.join(format!(".{name}.old-{pid}"));
        std::fs::rename(dir, &old)?;
        std::fs::rename(&tmp, dir)?;
        std::fs::remove_dir_all(&old)?;
    } else {
        std::fs::rename(&tmp, dir)?;
    }
    Ok(())
}

/// Removes `.NAME.tmp-*` and `.NAME.old-*` siblings a killed [`write_dir_atomic`] left.
fn remove_stale_siblings(parent: &Path, name: &str) -> std::io::Result<()> {
    let (tmp, old) = (format!(".{name}.tmp-"), format!(".{name}.old-"));
    for e in std::fs::read_dir(parent)? {
        let e = e?;
        let n = e.file_name().to_string_lossy().to_string();
        if n.starts_with(&tmp) || n.starts_with(&old) {
            let p = e.path();
            if p.is_dir() {
                std::fs::remove_dir_all(&p)?;
            } else {
                std::fs::remove_file(&p)?;
            }
        }
    }
    Ok(())
}

/// Encodes `img` as PNG and writes it atomically.
pub fn write_png(path: &Path, img: &image::DynamicImage) -> std::io::Result<()> {
    let mut bytes = Vec::new();
    img.write_to(
        &mut std::io::Cursor::new(&mut bytes),
        image::ImageFormat::Png,
    )
    .map_err(std::io::Error::other)?;
    write_atomic(path, &bytes)
}

/// Opens a regular file for reading, and its size in bytes. Refused before the open: a path that
/// is not a regular file (a FIFO would block, a device never end); and the open does not wait
/// should the path have become a FIFO since.
pub fn open_regular(path: &Path) -> std::io::Result<(std::fs::File, u64)> {
    let invalid = |m: &str| std::io::Error::new(std::io::ErrorKind::InvalidData, m.to_owned());
    // stat, not open: opening a FIFO waits for a writer.
    let meta = std::fs::metadata(path)?;
    if !meta.is_file() {
        return Err(invalid("not a regular file (a device, a pipe or a folder)"));
    }
    let mut opts = std::fs::OpenOptions::new();
    opts.read(true);
    #[cfg(unix)]
    {
        use std::os::unix::fs::OpenOptionsExt;
        opts.custom_flags(libc::O_NONBLOCK);
    }
    let f = opts.open(path)?;
    if !f.metadata()?.is_file() {
        return Err(invalid("not a regular file"));
    }
    Ok((f, meta.len()))
}

/// Reads a whole regular file of at most `limit` bytes. Refused before any read: a path that is
/// not a regular file (a FIFO would block, a device never end) and a file whose size is over
/// the limit; and the read itself stops past the limit, whatever size the file reported.
pub fn read_limited(path: &Path, limit: u64) -> std::io::Result<Vec<u8>> {
    use std::io::Read;
    let invalid = |m: String| std::io::Error::new(std::io::ErrorKind::InvalidData, m);
    let (f, len) = open_regular(path)?;
    if len > limit {
        return Err(invalid(format!(
            "{len} bytes, more than the {limit} this file may have"
        )));
    }
    let mut out = Vec::new();
    out.try_reserve_exact(len as usize)
        .map_err(|e| std::io::Error::new(std::io::ErrorKind::OutOfMemory, e.to_string()))?;
    // The file may grow after the stat: never take more than the limit.
    f.take(limit + 1).read_to_end(&mut out)?;
    if out.len() as u64 > limit {
        return Err(invalid(format!(
            "more than the {limit} bytes this file may have"
        )));
    }
    Ok(out)
}

/// [`read_limited`] as UTF-8 text.
pub fn read_to_string_limited(path: &Path, limit: u64) -> std::io::Result<String> {
    String::from_utf8(read_limited(path, limit)?).map_err(|e| {
        std::io::Error::new(
            std::io::ErrorKind::InvalidData,
            format!("not UTF-8 text (at byte {})", e.utf8_error().valid_up_to()),
        )
    })
}

#[cfg(test)]
mod tests {
    use std::path::Path;

    #[test]
    fn folders_are_replaced_as_a_whole() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.vrprop");
        super::write_dir_atomic(&p, &[("x", b"1"), ("y", b"1")]).unwrap();
        std::fs::create_dir(p.join("report")).unwrap();
        // A kill's leftovers are cleaned; entries that are not rewritten are kept.
        std::fs::create_dir(dir.path().join(".a.vrprop.tmp-1")).unwrap();
        super::write_dir_atomic(&p, &[("x", b"2"), ("y", b"2")]).unwrap();
        assert_eq!(std::fs::read(p.join("x")).unwrap(), b"2");
        assert!(p.join("report").is_dir());
        let names: Vec<_> = std::fs::read_dir(dir.path())
            .unwrap()
            .flatten()
            .map(|e| e.file_name())
            .collect();
        assert_eq!(names, vec![std::ffi::OsString::from("a.vrprop")]);
    }

    #[test]
    fn limited_reads_refuse_large_files() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.txt");
        std::fs::write(&p, "hello").unwrap();
        assert_eq!(super::read_to_string_limited(&p, 5).unwrap(), "hello");
        let e = super::read_limited(&p, 4).unwrap_err().to_string();
        assert!(e.contains("5 bytes") && e.contains('4'), "{e}");
        std::fs::write(&p, [0xff, 0xfe]).unwrap();
        assert!(super::read_to_string_limited(&p, 10).is_err());
        // Not regular files: refused at once, a FIFO without waiting for a writer.
        let e = super::read_limited(dir.path(), 10).unwrap_err().to_string();
        assert!(e.contains("not a regular file"), "{e}");
        #[cfg(unix)]
        {
            let fifo = dir.path().join("fifo");
            let ok = std::process::Command::new("mkfifo").arg(&fifo).status();
            if ok.is_ok_and(|s| s.success()) {
                let t0 = std::time::Instant::now();
                assert!(super::read_limited(&fifo, 10).is_err());
                assert!(t0.elapsed() < std::time::Duration::from_secs(1));
            }
            assert!(super::read_limited(Path::new("/dev/zero"), 1 << 20).is_err());
        }
    }

    #[test]
    fn atomic_write_replaces_content() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.bin");
        super::write_atomic(&p, b"one").unwrap();
        super::write_atomic(&p, b"two").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"two");
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
        assert!(super::write_atomic(&dir.path().join("missing/x"), b"x").is_err());
        // A killed write's temporary (its process is gone) is removed by the next write.
        #[cfg(target_os = "linux")]
        {
            let dead = dir.path().join(".a.bin.tmp-4000000000");
            std::fs::write(&dead, b"half").unwrap();
            super::write_atomic(&p, b"three").unwrap();
            assert!(!dead.exists());
            assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
        }
    }
}
