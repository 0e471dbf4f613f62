//! Binary tensor archives (model checkpoints).
//!
//! A checkpoint holds on the order of 200 000 `f32`s; as JSON that would be
//! several megabytes, slow to write every epoch, and would not round-trip
//! every bit pattern exactly. This is a small, documented, versioned binary
//! format instead.
//!
//! # Format, version 2
//!
//! All integers are little-endian. Offsets are from the start of the file.
//!
//! | offset        | size  | contents                                             |
//! |---------------|-------|------------------------------------------------------|
//! | 0             | 8     | magic bytes `CNETCKPT` (ASCII)                       |
//! | 8             | 4     | `u32` format version, currently `2`                  |
//! | 12            | 8     | `u64` header length `H` in bytes                     |
//! | 20            | `H`   | header: UTF-8 JSON, see below                        |
//! | 20 + `H`      | `D`   | tensor data: `f32` values, little-endian (IEEE 754)  |
//! | 20 + `H` + `D`| 8     | `u64` FNV-1a-64 checksum of bytes `0 .. 20 + H + D`  |
//!
//! The header is a JSON object
//!
//! ```json
//! {"meta": <any JSON>,
//!  "run": {"id": "traffic-s1", "config_hash": "9c0e..."},
//!  "tensors": [{"name": "w1", "rows": 64, "cols": 32, "offset": 0}, ...]}
//! ```
//!
//! `run` is the identity of the run the archive was saved for (its id and
//! the hash of its `config.json`, see [`super::RunDir::identity`]), so that a
//! checkpoint copied into another run is refused rather than trained on.
//! Version 1 is the same layout without `run`; it is still read (such an
//! archive simply has no identity to check).
//!
//! `meta` is opaque to this module (the trainer stores epoch counters,
//! optimiser settings and so on there). Each tensor entry gives its shape and
//! the byte `offset` of its first value *relative to the start of the data
//! section*. Tensors are stored one after another in header order, row-major,
//! with no padding, so the first tensor has offset 0, each next offset is the
//! previous offset plus `4 * rows * cols`, and `D` is the sum of
//! `4 * rows * cols` over all tensors. A tensor with zero rows or columns is
//! allowed and occupies no data bytes. Unknown header fields are rejected:
//! any change to the layout must bump the version.
//!
//! FNV-1a-64 uses offset basis `0xcbf29ce484222325` and prime
//! `0x100000001b3`. It is not cryptographic; it detects truncation and
//! bit rot (it catches every single-byte change).
//!
//! # Reading
//!
//! [`read_archive`] checks, in this order: the magic, the version (a newer
//! one is [`RunError::NewerFormat`], an older one [`RunError::OlderFormat`]),
//! that the file is long enough for the header, that the header is valid
//! JSON of the shape above, that the tensor offsets and sizes add up exactly
//! to the file length, and the checksum. Every failure is
//! [`RunError::Corrupt`] naming the file with a precise detail such as
//! `truncated: expected 1064 bytes, found 1000`, `checksum mismatch` or
//! `not a checkpoint (bad magic)`.
//!
//! Writing is atomic (see [`super::atomic`]), so a crash mid-save leaves the
//! previous archive in place, never a half-written one.

use std::fs;
use std::path::Path;

use serde::{Deserialize, Serialize};
use serde_json::Value;

/// The archive layout version written by this build. Versions 1 ..= this
/// are read; a newer one is refused ([`RunError::NewerFormat`]).
pub const ARCHIVE_VERSION: u32 = 2;
/// The oldest archive version this build still reads.
pub const ARCHIVE_OLDEST: u32 = 1;
use super::atomic::atomic_write;
use super::error::{Result, RunError};

/// The first eight bytes of every archive.
pub const ARCHIVE_MAGIC: &[u8; 8] = b"CNETCKPT";

/// Magic + version + header length.
const PREAMBLE_LEN: usize = 8 + 4 + 8;
/// The trailing checksum.
const CHECKSUM_LEN: usize = 8;

/// A tensor read back from an archive (owns its data).
#[derive(Clone, Debug, PartialEq)]
pub struct NamedTensor {
    pub name: String,
    pub rows: usize,
    pub cols: usize,
    /// Row-major, `rows * cols` values.
    pub data: Vec<f32>,
}

impl NamedTensor {
    /// Borrows this tensor for writing.
    pub fn as_ref(&self) -> NamedTensorRef<'_> {
        NamedTensorRef {
            name: &self.name,
            rows: self.rows,
            cols: self.cols,
            data: &self.data,
        }
    }
}

/// A tensor to be written, borrowing the caller's data so that saving a
/// checkpoint does not copy every parameter matrix.
#[derive(Clone, Copy, Debug)]
pub struct NamedTensorRef<'a> {
    pub name: &'a str,
    pub rows: usize,
    pub cols: usize,
    /// Row-major, must hold exactly `rows * cols` values.
    pub data: &'a [f32],
}

/// Whose checkpoint an archive is: the run id and its config hash.
#[derive(Serialize, Deserialize, Clone, Debug, PartialEq, Eq)]
#[serde(deny_unknown_fields)]
pub struct RunIdentity {
    pub id: String,
    pub config_hash: String,
}

/// A decoded archive.
#[derive(Clone, Debug, PartialEq)]
pub struct Archive {
    pub meta: Value,
    /// `None` for a version-1 archive, which predates identities.
    pub identity: Option<RunIdentity>,
    pub tensors: Vec<NamedTensor>,
}

#[derive(Serialize)]
struct HeaderOut<'a> {
    meta: &'a Value,
    #[serde(skip_serializing_if = "Option::is_none")]
    run: Option<&'a RunIdentity>,
    tensors: Vec<EntryOut<'a>>,
}

#[derive(Serialize)]
struct EntryOut<'a> {
    name: &'a str,
    rows: usize,
    cols: usize,
    offset: u64,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct HeaderIn {
    meta: Value,
    #[serde(default)]
    run: Option<RunIdentity>,
    tensors: Vec<EntryIn>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct EntryIn {
    name: String,
    rows: u64,
    cols: u64,
    offset: u64,
}

/// FNV-1a, 64-bit.
pub(crate) fn fnv1a64(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in bytes {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

/// Number of data bytes of a `rows x cols` tensor, if it fits in memory.
fn tensor_bytes(rows: u64, cols: u64) -> Option<u64> {
    let bytes = rows.checked_mul(cols)?.checked_mul(4)?;
    usize::try_from(bytes).ok()?;
    Some(bytes)
}

/// Serialises an archive into memory. The error is a detail message; the
/// caller attaches the path.
pub(crate) fn encode_archive(
    meta: &Value,
    identity: Option<&RunIdentity>,
    tensors: &[NamedTensorRef<'_>],
) -> std::result::Result<Vec<u8>, String> {
    let mut entries = Vec::with_capacity(tensors.len());
    let mut offset: u64 = 0;
    for t in tensors {
        let expected = t.rows.checked_mul(t.cols);
        if expected != Some(t.data.len()) {
            return Err(format!(
                "refusing to write tensor '{}': shape {}x{} does not match its {} values",
                t.name,
                t.rows,
                t.cols,
                t.data.len()
            ));
        }
        entries.push(EntryOut {
            name: t.name,
            rows: t.rows,
            cols: t.cols,
            offset,
        });
        let bytes = (t.data.len() as u64).saturating_mul(4);
        offset = offset.saturating_add(bytes);
    }
    let header = serde_json::to_vec(&HeaderOut {
        meta,
        run: identity,
        tensors: entries,
    })
    .map_err(|e| format!("cannot serialise archive header: {e}"))?;
    let data_len = usize::try_from(offset).map_err(|_| "archive too large".to_string())?;
    let total = PREAMBLE_LEN
        .checked_add(header.len())
        .and_then(|n| n.checked_add(data_len))
        .and_then(|n| n.checked_add(CHECKSUM_LEN))
        .ok_or_else(|| "archive too large".to_string())?;

    let mut out = Vec::with_capacity(total);
    out.extend_from_slice(ARCHIVE_MAGIC);
    out.extend_from_slice(&ARCHIVE_VERSION.to_le_bytes());
    out.extend_from_slice(&(header.len() as u64).to_le_bytes());
    out.extend_from_slice(&header);
    for t in tensors {
        for v in t.data {
            out.extend_from_slice(&v.to_le_bytes());
        }
    }
    let sum = fnv1a64(&out);
    out.extend_from_slice(&sum.to_le_bytes());
    Ok(out)
}

/// Atomically writes an archive holding `meta` and `tensors` to `path`.
///
/// Fails with [`RunError::Corrupt`] (and writes nothing) if a tensor's data
/// length is not `rows * cols`, rather than saving an unreadable file.
pub fn write_archive(path: &Path, meta: &Value, tensors: &[NamedTensorRef<'_>]) -> Result<()> {
    let bytes = encode_archive(meta, None, tensors).map_err(|d| RunError::corrupt(path, d))?;
    atomic_write(path, &bytes)
}

/// Reads and fully validates an archive written by [`write_archive`].
///
/// A missing file is [`RunError::NotFound`]; see the module docs for the
/// checks made and the errors returned.
pub fn read_archive(path: &Path) -> Result<(Value, Vec<NamedTensor>)> {
    let a = read_archive_full(path)?;
    Ok((a.meta, a.tensors))
}

/// [`read_archive`], also returning the identity the archive carries.
pub fn read_archive_full(path: &Path) -> Result<Archive> {
    let bytes = fs::read(path).map_err(|e| RunError::io_or_not_found(path, e))?;
    decode_archive_full(&bytes).map_err(|e| e.at(path))
}

/// A decoding failure, before the path is attached.
#[derive(Debug)]
pub(crate) enum DecodeError {
    Corrupt(String),
    Newer(u32),
    Older(u32),
}

impl DecodeError {
    fn at(self, path: &Path) -> RunError {
        match self {
            DecodeError::Corrupt(d) => RunError::corrupt(path, d),
            DecodeError::Newer(found) => RunError::NewerFormat {
                path: path.to_path_buf(),
                found,
                supported: ARCHIVE_VERSION,
            },
            DecodeError::Older(found) => RunError::OlderFormat {
                path: path.to_path_buf(),
                found,
                supported: ARCHIVE_OLDEST,
            },
        }
    }
}

fn truncated_at_least(expected: u64, found: usize) -> DecodeError {
    DecodeError::Corrupt(format!(
        "truncated: expected at least {expected} bytes, found {found}"
    ))
}

fn le_u32(b: &[u8]) -> Option<u32> {
    Some(u32::from_le_bytes(b.try_into().ok()?))
}

fn le_u64(b: &[u8]) -> Option<u64> {
    Some(u64::from_le_bytes(b.try_into().ok()?))
}

/// Whether the last 8 bytes are the checksum of everything before them.
fn checksum_ok(bytes: &[u8]) -> bool {
    let Some(split) = bytes.len().checked_sub(CHECKSUM_LEN) else {
        return false;
    };
    let (body, stored) = bytes.split_at(split);
    le_u64(stored) == Some(fnv1a64(body))
}

#[cfg(test)]
pub(crate) fn decode_archive(
    bytes: &[u8],
) -> std::result::Result<(Value, Vec<NamedTensor>), DecodeError> {
    decode_archive_full(bytes).map(|a| (a.meta, a.tensors))
}

pub(crate) fn decode_archive_full(bytes: &[u8]) -> std::result::Result<Archive, DecodeError> {
    let len = bytes.len();
    let min_len = (PREAMBLE_LEN + CHECKSUM_LEN) as u64;

    // Magic: compare what is there, so a short non-checkpoint file is
    // "bad magic" and a short prefix of a checkpoint is "truncated".
    let magic_part = &bytes[..len.min(ARCHIVE_MAGIC.len())];
    if magic_part != &ARCHIVE_MAGIC[..magic_part.len()] {
        return Err(DecodeError::Corrupt("not a checkpoint (bad magic)".into()));
    }
    if len < PREAMBLE_LEN {
        return Err(truncated_at_least(min_len, len));
    }

    let version = bytes.get(8..12).and_then(le_u32).unwrap_or(0);
    if version > ARCHIVE_VERSION {
        return Err(DecodeError::Newer(version));
    }
    if version < ARCHIVE_OLDEST {
        return Err(DecodeError::Older(version));
    }

    let header_len = bytes.get(12..20).and_then(le_u64).unwrap_or(0);
    let header_end = match header_len.checked_add(PREAMBLE_LEN as u64) {
        Some(n) if n.checked_add(CHECKSUM_LEN as u64).is_some() => n,
        _ => {
            return Err(DecodeError::Corrupt(format!(
                "header length {header_len} is implausible"
            )));
        }
    };
    let at_least = header_end + CHECKSUM_LEN as u64;
    if (len as u64) < at_least {
        return Err(truncated_at_least(at_least, len));
    }
    // Fits: header_end < len, which is a usize.
    let header_end = header_end as usize;
    let header_bytes = &bytes[PREAMBLE_LEN..header_end];

    let header: HeaderIn = match serde_json::from_slice(header_bytes) {
        Ok(h) => h,
        Err(e) if !checksum_ok(bytes) => {
            return Err(DecodeError::Corrupt(format!(
                "checksum mismatch (header unreadable: {e})"
            )));
        }
        Err(e) => return Err(DecodeError::Corrupt(format!("bad header: {e}"))),
    };

    // Sizes must add up exactly.
    let mut data_len: u64 = 0;
    for t in &header.tensors {
        if t.offset != data_len {
            return Err(DecodeError::Corrupt(format!(
                "tensor '{}': offset {} but the previous tensors end at {}",
                t.name, t.offset, data_len
            )));
        }
        match tensor_bytes(t.rows, t.cols).and_then(|s| data_len.checked_add(s)) {
            Some(end) => data_len = end,
            None => {
                return Err(DecodeError::Corrupt(format!(
                    "tensor '{}': implausible shape {}x{}",
                    t.name, t.rows, t.cols
                )));
            }
        }
    }
    let expected = (header_end as u64)
        .checked_add(data_len)
        .and_then(|n| n.checked_add(CHECKSUM_LEN as u64));
    let Some(expected) = expected else {
        return Err(DecodeError::Corrupt("tensor sizes overflow".into()));
    };
    if expected != len as u64 {
        let what = if checksum_ok(bytes) {
            "sizes do not add up"
        } else if (len as u64) < expected {
            "truncated"
        } else {
            "trailing data"
        };
        return Err(DecodeError::Corrupt(format!(
            "{what}: expected {expected} bytes, found {len}"
        )));
    }

    let data_end = len - CHECKSUM_LEN;
    let stored = bytes.get(data_end..).and_then(le_u64).unwrap_or(0);
    let computed = fnv1a64(&bytes[..data_end]);
    if stored != computed {
        return Err(DecodeError::Corrupt(format!(
            "checksum mismatch: stored {stored:016x}, computed {computed:016x}"
        )));
    }

    let data = &bytes[header_end..data_end];
    let mut tensors = Vec::with_capacity(header.tensors.len());
    for t in header.tensors {
        // The loop above proved offset + size <= data.len() and that the
        // sizes fit in usize.
        let start = t.offset as usize;
        let n = (t.rows * t.cols) as usize;
        let chunk = data.get(start..start + 4 * n).unwrap_or(&[]);
        let values: Vec<f32> = chunk
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect();
        if values.len() != n {
            return Err(DecodeError::Corrupt(format!(
                "tensor '{}': internal size error",
                t.name
            )));
        }
        tensors.push(NamedTensor {
            name: t.name,
            rows: t.rows as usize,
            cols: t.cols as usize,
            data: values,
        });
    }
    if version == 1 && header.run.is_some() {
        return Err(DecodeError::Corrupt(
            "a version-1 archive cannot carry a run identity".into(),
        ));
    }
    Ok(Archive {
        meta: header.meta,
        identity: header.run,
        tensors,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    /// Deterministic pseudo-random finite floats (xorshift64*), covering
    /// many exponents and both signs, plus a few special values.
    fn random_floats(n: usize, seed: u64) -> Vec<f32> {
        let mut s = seed | 1;
        let mut out = Vec::with_capacity(n);
        for _ in 0..n {
            s ^= s >> 12;
            s ^= s << 25;
            s ^= s >> 27;
            let r = s.wrapping_mul(0x2545_f491_4f6c_dd1d);
            let mut v = f32::from_bits((r >> 32) as u32);
            if !v.is_finite() {
                v = (r as u32) as f32 * 1e-9;
            }
            out.push(v);
        }
        out.extend_from_slice(&[0.0, -0.0, f32::MIN_POSITIVE, f32::MAX, -1.5e-42]);
        out
    }

    struct Fixture {
        _dir: tempfile::TempDir,
        path: std::path::PathBuf,
        meta: Value,
        tensors: Vec<NamedTensor>,
    }

    fn fixture() -> Fixture {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("model.ckpt");
        let meta = json!({"epoch": 12, "lr": 0.003, "note": "ünïcode"});
        let tensors = vec![
            NamedTensor {
                name: "w1".into(),
                rows: 7,
                cols: 5,
                data: random_floats(30, 42),
            },
            NamedTensor {
                name: "empty".into(),
                rows: 0,
                cols: 9,
                data: vec![],
            },
            NamedTensor {
                name: "b1".into(),
                rows: 1,
                cols: 3,
                data: vec![1.0, -2.0, 3.5],
            },
        ];
        let refs: Vec<_> = tensors.iter().map(NamedTensor::as_ref).collect();
        write_archive(&path, &meta, &refs).unwrap();
        Fixture {
            _dir: dir,
            path,
            meta,
            tensors,
        }
    }

    fn expect_corrupt(path: &Path, needle: &str) -> String {
        match read_archive(path) {
            Err(e @ RunError::Corrupt { .. }) => {
                let msg = e.to_string();
                assert!(
                    msg.contains(&path.display().to_string()),
                    "message does not name the file: {msg}"
                );
                assert!(msg.contains(needle), "expected {needle:?} in {msg}");
                msg
            }
            other => panic!("expected Corrupt containing {needle:?}, got {other:?}"),
        }
    }

    #[test]
    fn archive_round_trip_is_bit_exact_including_empty_tensor() {
        let f = fixture();
        let (meta, tensors) = read_archive(&f.path).unwrap();
        assert_eq!(meta, f.meta);
        assert_eq!(tensors.len(), 3);
        for (got, want) in tensors.iter().zip(&f.tensors) {
            assert_eq!(got.name, want.name);
            assert_eq!((got.rows, got.cols), (want.rows, want.cols));
            let gb: Vec<u32> = got.data.iter().map(|v| v.to_bits()).collect();
            let wb: Vec<u32> = want.data.iter().map(|v| v.to_bits()).collect();
            assert_eq!(gb, wb, "tensor {}", want.name);
        }
        assert!(tensors[1].data.is_empty());
    }

    #[test]
    fn archive_round_trip_large_checkpoint() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("big.bin");
        let data = random_floats(200_000, 7);
        let t = NamedTensorRef {
            name: "big",
            rows: 1,
            cols: data.len(),
            data: &data,
        };
        write_archive(&path, &json!(null), &[t]).unwrap();
        let (_, back) = read_archive(&path).unwrap();
        assert_eq!(back.len(), 1);
        assert!(
            back[0]
                .data
                .iter()
                .zip(&data)
                .all(|(a, b)| a.to_bits() == b.to_bits())
        );
    }

    #[test]
    fn archive_layout_matches_documentation() {
        let f = fixture();
        let bytes = fs::read(&f.path).unwrap();
        assert_eq!(&bytes[0..8], b"CNETCKPT");
        assert_eq!(u32::from_le_bytes(bytes[8..12].try_into().unwrap()), 2);
        let h = u64::from_le_bytes(bytes[12..20].try_into().unwrap()) as usize;
        let header: Value = serde_json::from_slice(&bytes[20..20 + h]).unwrap();
        assert_eq!(header["tensors"][0]["offset"], 0);
        assert_eq!(header["tensors"][1]["offset"], 35 * 4);
        assert_eq!(header["tensors"][2]["offset"], 35 * 4);
        assert_eq!(bytes.len(), 20 + h + (35 + 3) * 4 + 8);
        let n = bytes.len();
        let stored = u64::from_le_bytes(bytes[n - 8..].try_into().unwrap());
        assert_eq!(stored, fnv1a64(&bytes[..n - 8]));
    }

    #[test]
    fn fnv1a64_matches_reference_values() {
        assert_eq!(fnv1a64(b""), 0xcbf29ce484222325);
        assert_eq!(fnv1a64(b"a"), 0xaf63dc4c8601ec8c);
        assert_eq!(fnv1a64(b"foobar"), 0x85944171f73967e8);
    }

    #[test]
    fn archive_truncated_at_several_lengths_is_corrupt_naming_the_file() {
        let f = fixture();
        let full = fs::read(&f.path).unwrap();
        let h = u64::from_le_bytes(full[12..20].try_into().unwrap()) as usize;
        let cuts = [
            0,
            3,
            8,
            11,
            19,
            20,
            20 + h / 2,
            20 + h,
            20 + h + 10,
            full.len() - 9,
            full.len() - 8,
            full.len() - 1,
        ];
        for cut in cuts {
            fs::write(&f.path, &full[..cut]).unwrap();
            let msg = expect_corrupt(&f.path, "truncated");
            assert!(msg.contains(&format!("found {cut}")), "{msg}");
        }
        // The exact expectation is given once the header is readable.
        fs::write(&f.path, &full[..full.len() - 1]).unwrap();
        expect_corrupt(
            &f.path,
            &format!(
                "truncated: expected {} bytes, found {}",
                full.len(),
                full.len() - 1
            ),
        );
    }

    #[test]
    fn archive_flipped_data_byte_is_checksum_mismatch() {
        let f = fixture();
        let mut bytes = fs::read(&f.path).unwrap();
        let n = bytes.len();
        bytes[n - 8 - 5] ^= 0x10;
        fs::write(&f.path, &bytes).unwrap();
        expect_corrupt(&f.path, "checksum mismatch");
    }

    #[test]
    fn archive_every_single_byte_flip_is_detected() {
        let f = fixture();
        let good = fs::read(&f.path).unwrap();
        for i in 0..good.len() {
            let mut bytes = good.clone();
            bytes[i] ^= 0x01;
            assert!(
                decode_archive(&bytes).is_err(),
                "flipping byte {i} went unnoticed"
            );
        }
    }

    #[test]
    fn archive_flipped_header_byte_is_checksum_mismatch() {
        let f = fixture();
        let mut bytes = fs::read(&f.path).unwrap();
        // Break the JSON syntax: the opening brace of the header.
        assert_eq!(bytes[20], b'{');
        bytes[20] = b'[';
        fs::write(&f.path, &bytes).unwrap();
        expect_corrupt(&f.path, "checksum mismatch");
    }

    #[test]
    fn archive_bad_magic_is_corrupt() {
        let f = fixture();
        let mut bytes = fs::read(&f.path).unwrap();
        bytes[0] = b'X';
        fs::write(&f.path, &bytes).unwrap();
        expect_corrupt(&f.path, "not a checkpoint (bad magic)");
        fs::write(&f.path, b"{\"json\": true}").unwrap();
        expect_corrupt(&f.path, "bad magic");
        fs::write(&f.path, b"CN").unwrap();
        expect_corrupt(&f.path, "truncated");
    }

    #[test]
    fn archive_newer_version_is_newer_format() {
        let f = fixture();
        let mut bytes = fs::read(&f.path).unwrap();
        bytes[8..12].copy_from_slice(&7u32.to_le_bytes());
        fs::write(&f.path, &bytes).unwrap();
        let err = read_archive(&f.path).unwrap_err();
        assert!(
            matches!(
                err,
                RunError::NewerFormat {
                    found: 7,
                    supported: ARCHIVE_VERSION,
                    ..
                }
            ),
            "{err:?}"
        );
        let msg = err.to_string();
        assert!(msg.contains("model.ckpt") && msg.contains("newer"), "{msg}");
    }

    #[test]
    fn archive_version_1_without_identity_still_loads_and_with_one_is_corrupt() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("old.ckpt");
        let data = [1.5f32, -2.0];
        let t = [NamedTensorRef {
            name: "w",
            rows: 1,
            cols: 2,
            data: &data,
        }];
        let as_v1 = |identity: Option<&RunIdentity>| {
            let mut b = encode_archive(&json!({"epoch": 3}), identity, &t).unwrap();
            b[8..12].copy_from_slice(&1u32.to_le_bytes());
            let n = b.len() - 8;
            let sum = fnv1a64(&b[..n]);
            b[n..].copy_from_slice(&sum.to_le_bytes());
            b
        };
        fs::write(&p, as_v1(None)).unwrap();
        let a = read_archive_full(&p).unwrap();
        assert_eq!(a.meta["epoch"], 3);
        assert_eq!(a.identity, None);
        assert_eq!(a.tensors[0].data, data);
        let id = RunIdentity {
            id: "r".into(),
            config_hash: "00".into(),
        };
        fs::write(&p, as_v1(Some(&id))).unwrap();
        expect_corrupt(&p, "version-1 archive cannot carry a run identity");
        // Version 2 keeps the identity.
        write_archive(&p, &json!({}), &[]).unwrap();
        assert_eq!(read_archive_full(&p).unwrap().identity, None);
        let b = encode_archive(&json!({}), Some(&id), &t).unwrap();
        fs::write(&p, b).unwrap();
        assert_eq!(read_archive_full(&p).unwrap().identity, Some(id));
    }

    #[test]
    fn archive_older_version_is_older_format() {
        let f = fixture();
        let mut bytes = fs::read(&f.path).unwrap();
        bytes[8..12].copy_from_slice(&0u32.to_le_bytes());
        fs::write(&f.path, &bytes).unwrap();
        let err = read_archive(&f.path).unwrap_err();
        assert!(
            matches!(err, RunError::OlderFormat { found: 0, .. }),
            "{err:?}"
        );
    }

    #[test]
    fn archive_trailing_garbage_is_corrupt() {
        let f = fixture();
        let mut bytes = fs::read(&f.path).unwrap();
        bytes.extend_from_slice(b"junk");
        fs::write(&f.path, &bytes).unwrap();
        expect_corrupt(&f.path, "trailing data");
    }

    #[test]
    fn archive_missing_file_is_not_found() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("absent.bin");
        let err = read_archive(&p).unwrap_err();
        assert!(matches!(err, RunError::NotFound { .. }), "{err:?}");
        assert!(err.to_string().contains("absent.bin"));
    }

    #[test]
    fn archive_write_rejects_shape_mismatch_and_writes_nothing() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("bad.bin");
        let data = [1.0f32, 2.0, 3.0];
        let t = NamedTensorRef {
            name: "w",
            rows: 2,
            cols: 2,
            data: &data,
        };
        let err = write_archive(&p, &json!({}), &[t]).unwrap_err();
        assert!(matches!(err, RunError::Corrupt { .. }), "{err:?}");
        assert!(err.to_string().contains("'w'"), "{err}");
        assert!(!p.exists());
        assert_eq!(fs::read_dir(dir.path()).unwrap().count(), 0);
    }
}
