//! NumPy `.npy` arrays (format 1.0 written; 1.0, 2.0 and 3.0 read), little-endian f32, C order:
//! the file format of every array artifact (deformations `[K, V, 3]`, aligned sets, labels).
//!
//! The reader never trusts the header: the shape's element count must match the bytes that
//! follow it exactly, and the count is bounded before anything is allocated.

use std::path::{Path, PathBuf};

/// Errors of reading and writing `.npy` files.
#[derive(Debug, thiserror::Error)]
pub enum NpyError {
    /// The file could not be read or written.
    #[error("'{path}': {source} (check the path and its permissions)")]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// The content is not a `.npy` array vrprops can use.
    #[error("'{path}', byte offset {offset}: {message}")]
    Format {
        /// The file.
        path: PathBuf,
        /// Where the problem is.
        offset: usize,
        /// What is wrong and what to do.
        message: String,
    },
    /// The data does not match the shape given to the writer.
    #[error("array of {len} values does not have shape {shape:?}")]
    Shape {
        /// The shape.
        shape: Vec<usize>,
        /// The number of values.
        len: usize,
    },
}

/// A dense f32 array in C order.
#[derive(Debug, Clone, PartialEq)]
pub struct ArrayF32 {
    /// Extent of each axis.
    pub shape: Vec<usize>,
    /// `shape.iter().product()` values, last axis fastest.
    pub data: Vec<f32>,
}

/// Largest array accepted by the reader, in elements (4 GiB of f32).
pub const MAX_ELEMENTS: usize = 1 << 30;

const MAGIC: &[u8] = b"\x93NUMPY";

/// The format 1.0 header of an f32 C-order array of `shape` (padded to 64 bytes, as numpy
/// does); the data, `4 * product(shape)` bytes, follows it.
pub fn header(shape: &[usize]) -> Vec<u8> {
    header_dtype("<f4", shape)
}

/// The format 1.0 header of a C-order array of dtype `descr` (`<f4`, `|u1`) and `shape`.
pub fn header_dtype(descr: &str, shape: &[usize]) -> Vec<u8> {
    let dims = match shape.len() {
        1 => format!("({},)", shape[0]),
        _ => format!(
            "({})",
            shape
                .iter()
                .map(|d| d.to_string())
                .collect::<Vec<_>>()
                .join(", ")
        ),
    };
    let mut header = format!("{{'descr': '{descr}', 'fortran_order': False, 'shape': {dims}, }}");
    let total = MAGIC.len() + 2 + 2 + header.len() + 1;
    header.extend(std::iter::repeat_n(' ', (64 - total % 64) % 64));
    header.push('\n');
    let mut out = Vec::with_capacity(10 + header.len());
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&[1, 0]);
    out.extend_from_slice(&(header.len() as u16).to_le_bytes());
    out.extend_from_slice(header.as_bytes());
    out
}

/// Encodes `data` with `shape` as a format 1.0 `.npy`.
pub fn to_bytes(shape: &[usize], data: &[f32]) -> Result<Vec<u8>, NpyError> {
    let count = shape.iter().try_fold(1usize, |a, &b| a.checked_mul(b));
    if count != Some(data.len()) {
        return Err(NpyError::Shape {
            shape: shape.to_vec(),
            len: data.len(),
        });
    }
    let mut out = header(shape);
    out.reserve(4 * data.len());
    for v in data {
        out.extend_from_slice(&v.to_le_bytes());
    }
    Ok(out)
}

/// Writes an array to `path` atomically.
pub fn write(path: &Path, shape: &[usize], data: &[f32]) -> Result<(), NpyError> {
    let bytes = to_bytes(shape, data)?;
    crate::fsio::write_atomic(path, &bytes).map_err(|source| NpyError::Io {
        path: path.to_path_buf(),
        source,
    })
}

/// Reads an f32 array from `path`, streaming the data into the array: the memory held is the
/// array and two 1 MiB buffers, never the file's bytes beside it (a deformation set may be GBs).
pub fn read(path: &Path) -> Result<ArrayF32, NpyError> {
    use std::io::Read;
    let io = |source| NpyError::Io {
        path: path.to_path_buf(),
        source,
    };
    let (file, len) = crate::fsio::open_regular(path).map_err(io)?;
    let mut f = std::io::BufReader::with_capacity(CHUNK, file);
    let head = read_header_bytes(&mut f, path)?;
    let total = usize::try_from(len).unwrap_or(usize::MAX);
    let (shape, end) = parse(&head, total, path, Dtype::F32)?;
    let count = total.saturating_sub(end) / 4;
    let mut data = Vec::new();
    data.try_reserve_exact(count)
        .map_err(|e| NpyError::Format {
            path: path.to_path_buf(),
            offset: end,
            message: format!("cannot allocate {count} values: {e}"),
        })?;
    let mut buf = vec![0u8; CHUNK];
    let mut body = f.take(4 * count as u64);
    while data.len() < count {
        let want = (4 * (count - data.len())).min(CHUNK);
        body.read_exact(&mut buf[..want]).map_err(io)?;
        data.extend(
            buf[..want]
                .chunks_exact(4)
                .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])),
        );
    }
    Ok(ArrayF32 { shape, data })
}

/// Bytes read at a time by [`read`].
const CHUNK: usize = 1 << 20;

/// Largest header [`read`] accepts (numpy writes under 1 KiB).
const MAX_HEADER: usize = 1 << 20;

/// The magic, version, length field and header text at the start of a `.npy` stream.
fn read_header_bytes(f: &mut impl std::io::Read, path: &Path) -> Result<Vec<u8>, NpyError> {
    let mut head = vec![0u8; 12];
    let got = read_up_to(f, &mut head).map_err(|source| NpyError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    head.truncate(got);
    let (len, start) = match head.get(6) {
        Some(1) if got >= 10 => (usize::from(u16::from_le_bytes([head[8], head[9]])), 10),
        Some(2 | 3) if got >= 12 => (
            u32::from_le_bytes([head[8], head[9], head[10], head[11]]) as usize,
            12,
        ),
        // parse() names what is wrong.
        _ => return Ok(head),
    };
    if len > MAX_HEADER {
        return Err(NpyError::Format {
            path: path.to_path_buf(),
            offset: 8,
            message: format!("a header of {len} bytes is over the {MAX_HEADER} accepted"),
        });
    }
    // A header shorter than the bytes already read needs no more.
    head.resize((start + len).max(got), 0);
    let more = read_up_to(f, &mut head[got..]).map_err(|source| NpyError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    head.truncate(got + more);
    Ok(head)
}

/// Reads until `buf` is full or the stream ends; the bytes read.
fn read_up_to(f: &mut impl std::io::Read, buf: &mut [u8]) -> std::io::Result<usize> {
    let mut at = 0;
    while at < buf.len() {
        match f.read(&mut buf[at..]) {
            Ok(0) => break,
            Ok(n) => at += n,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
    Ok(at)
}

/// Decodes a `.npy` held in `bytes`; `path` names it in messages.
pub fn from_bytes(bytes: &[u8], path: &Path) -> Result<ArrayF32, NpyError> {
    let (shape, end) = parse(bytes, bytes.len(), path, Dtype::F32)?;
    let data = bytes[end..]
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect();
    Ok(ArrayF32 { shape, data })
}

/// A dense u8 array in C order (images).
#[derive(Debug, Clone, PartialEq)]
pub struct ArrayU8 {
    /// Extent of each axis.
    pub shape: Vec<usize>,
    /// `shape.iter().product()` values, last axis fastest.
    pub data: Vec<u8>,
}

/// Decodes a `.npy` of dtype `|u1` held in `bytes`.
pub fn u8_from_bytes(bytes: &[u8], path: &Path) -> Result<ArrayU8, NpyError> {
    let (shape, end) = parse(bytes, bytes.len(), path, Dtype::U8)?;
    Ok(ArrayU8 {
        shape,
        data: bytes[end..].to_vec(),
    })
}

/// Reads a u8 array from `path`.
pub fn read_u8(path: &Path) -> Result<ArrayU8, NpyError> {
    let bytes = std::fs::read(path).map_err(|source| NpyError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    u8_from_bytes(&bytes, path)
}

/// Encodes u8 `data` with `shape` as a format 1.0 `.npy` of dtype `|u1`.
pub fn u8_to_bytes(shape: &[usize], data: &[u8]) -> Result<Vec<u8>, NpyError> {
    let count = shape.iter().try_fold(1usize, |a, &b| a.checked_mul(b));
    if count != Some(data.len()) {
        return Err(NpyError::Shape {
            shape: shape.to_vec(),
            len: data.len(),
        });
    }
    let mut out = header_dtype("|u1", shape);
    out.extend_from_slice(data);
    Ok(out)
}

#[derive(Clone, Copy, PartialEq)]
enum Dtype {
    F32,
    U8,
}

/// Checks the header at the start of `bytes` against a file of `total` bytes: the shape and the
/// offset of the data.
fn parse(
    bytes: &[u8],
    total: usize,
    path: &Path,
    dtype: Dtype,
) -> Result<(Vec<usize>, usize), NpyError> {
    let err = |offset: usize, message: String| NpyError::Format {
        path: path.to_path_buf(),
        offset,
        message,
    };
    if !bytes.starts_with(MAGIC) {
        return Err(err(
            0,
            "not a NumPy .npy file (missing the \\x93NUMPY magic)".into(),
        ));
    }
    if bytes.len() < 10 {
        return Err(err(bytes.len(), "truncated header".into()));
    }
    let (header_len, start): (usize, usize) = match bytes[6] {
        1 => (u16::from_le_bytes([bytes[8], bytes[9]]) as usize, 10),
        2 | 3 if bytes.len() >= 12 => (
            u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize,
            12,
        ),
        v => return Err(err(6, format!("unsupported .npy format version {v}"))),
    };
    let end = start
        .checked_add(header_len)
        .filter(|&e| e <= bytes.len())
        .ok_or_else(|| {
            err(
                start,
                format!("header of {header_len} bytes runs past the end of the file"),
            )
        })?;
    let header = std::str::from_utf8(&bytes[start..end])
        .map_err(|_| err(start, "the header is not text".into()))?;
    let field = |key: &str| -> Option<&str> {
        let at = header.find(&format!("'{key}'"))?;
        let rest = header[at + key.len() + 2..]
            .trim_start()
            .strip_prefix(':')?
            .trim_start();
        Some(rest)
    };
    let descr = field("descr").ok_or_else(|| err(start, "the header has no 'descr'".into()))?;
    let (ok, width, want) = match dtype {
        Dtype::F32 => (
            descr.starts_with("'<f4'") || descr.starts_with("'float32'"),
            4,
            "little-endian float32 ('<f4'); convert with numpy: a.astype('<f4')",
        ),
        Dtype::U8 => (
            descr.starts_with("'|u1'") || descr.starts_with("'uint8'"),
            1,
            "uint8 ('|u1'); convert with numpy: a.astype('u1')",
        ),
    };
    if !ok {
        return Err(err(
            start,
            format!(
                "dtype {} is not {want}",
                descr.split(',').next().unwrap_or("")
            ),
        ));
    }
    let fortran = field("fortran_order")
        .ok_or_else(|| err(start, "the header has no 'fortran_order'".into()))?;
    if !fortran.starts_with("False") {
        return Err(err(
            start,
            "Fortran-order arrays are not supported; save with np.ascontiguousarray".into(),
        ));
    }
    let shape_txt = field("shape").ok_or_else(|| err(start, "the header has no 'shape'".into()))?;
    let inner = shape_txt
        .strip_prefix('(')
        .and_then(|s| s.split(')').next())
        .ok_or_else(|| err(start, format!("malformed shape {shape_txt}")))?;
    let mut shape = Vec::new();
    for d in inner.split(',').map(str::trim).filter(|d| !d.is_empty()) {
        shape.push(d.parse::<usize>().map_err(|_| {
            err(
                start,
                format!("shape entry '{d}' is not a non-negative integer"),
            )
        })?);
    }
    let count = shape
        .iter()
        .try_fold(1usize, |a, &b| a.checked_mul(b))
        .filter(|&c| c <= MAX_ELEMENTS)
        .ok_or_else(|| {
            err(
                start,
                format!("shape {shape:?} is larger than the {MAX_ELEMENTS} elements accepted"),
            )
        })?;
    let body = total.saturating_sub(end);
    if body != count * width {
        return Err(err(
            end,
            format!(
                "shape {shape:?} needs {} data bytes but the file has {body}",
                count * width,
            ),
        ));
    }
    Ok((shape, end))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_alignment() {
        for shape in [vec![2usize, 3, 3], vec![5], vec![0, 4], vec![]] {
            let n: usize = shape.iter().product();
            let data: Vec<f32> = (0..n).map(|i| i as f32 * 0.5 - 1.0).collect();
            let b = to_bytes(&shape, &data).unwrap();
            let header_end = 10 + u16::from_le_bytes([b[8], b[9]]) as usize;
            assert_eq!(header_end % 64, 0);
            assert_eq!(b[header_end - 1], b'\n');
            let a = from_bytes(&b, Path::new("t.npy")).unwrap();
            assert_eq!((a.shape, a.data), (shape, data));
        }
        assert!(to_bytes(&[2, 2], &[1.0]).is_err());
        let img: Vec<u8> = (0..24).collect();
        let b = u8_to_bytes(&[2, 2, 2, 3], &img).unwrap();
        let a = u8_from_bytes(&b, Path::new("i.npy")).unwrap();
        assert_eq!((a.shape, a.data), (vec![2, 2, 2, 3], img));
        assert!(from_bytes(&b, Path::new("i.npy")).is_err(), "u8 is not f32");
        assert!(u8_from_bytes(&b[..b.len() - 1], Path::new("i.npy")).is_err());
    }

    fn replace(b: &[u8], from: &str, to: &str) -> Vec<u8> {
        let at = b
            .windows(from.len())
            .position(|w| w == from.as_bytes())
            .unwrap();
        [&b[..at], to.as_bytes(), &b[at + from.len()..]].concat()
    }

    #[test]
    fn headers_are_not_trusted() {
        let mut b = to_bytes(&[2, 3], &[0.0; 6]).unwrap();
        assert!(from_bytes(&b[..b.len() - 1], Path::new("t.npy")).is_err());
        let s = replace(&b, "(2, 3)", "(9, 3)");
        assert!(from_bytes(&s, Path::new("t.npy"))
            .unwrap_err()
            .to_string()
            .contains("needs 108 data bytes"));
        let huge = replace(
            &b,
            &format!("(2, 3), }}{}", " ".repeat(17)),
            "(99999999999999, 99999), }",
        );
        assert!(from_bytes(&huge, Path::new("t.npy"))
            .unwrap_err()
            .to_string()
            .contains("larger than"));
        b[0] = b'X';
        assert!(from_bytes(&b, Path::new("t.npy")).is_err());
        let f8 = replace(&to_bytes(&[1], &[0.0]).unwrap(), "<f4", "<f8");
        assert!(from_bytes(&f8, Path::new("t.npy"))
            .unwrap_err()
            .to_string()
            .contains("float32"));
    }

    #[test]
    fn the_streaming_reader_agrees_with_the_bytes_reader() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.npy");
        // More than one read chunk, so the loop runs more than once.
        let n = CHUNK / 4 * 2 + 7;
        let data: Vec<f32> = (0..n).map(|i| i as f32 * 0.25).collect();
        let good = to_bytes(&[n], &data).unwrap();
        std::fs::write(&p, &good).unwrap();
        assert_eq!(read(&p).unwrap().data, data);
        let small = to_bytes(&[2, 3], &[1.0; 6]).unwrap();
        let cases = (0..small.len()).map(|cut| small[..cut].to_vec()).chain([
            replace(&small, "(2, 3)", "(9, 3)"),
            [&small[..], &[0u8; 4][..]].concat(),
            // Header lengths shorter than the bytes read with them.
            b"\x93NUMPY\x01\x00\x00\x00XY".to_vec(),
            b"\x93NUMPY\x01\x00\x01\x00XY".to_vec(),
            b"\x93NUMPY\x01\x00\x00\x00X".to_vec(),
            b"\x93NUMPY\x02\x00\x00\x00\x00\x00XY".to_vec(),
        ]);
        for bytes in cases {
            std::fs::write(&p, &bytes).unwrap();
            assert_eq!(
                read(&p).map_err(|e| e.to_string()),
                from_bytes(&bytes, &p).map_err(|e| e.to_string()),
                "{} bytes",
                bytes.len()
            );
        }
        assert!(read(dir.path()).is_err(), "a folder is refused");
    }
}
