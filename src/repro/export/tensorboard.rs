//! TensorBoard event files of a run's scalars, written without TensorFlow.
//!
//! An event file is a sequence of TFRecord records, each
//!
//! ```text
//! u64 length (little-endian) | u32 masked CRC32C of the length bytes | data | u32 masked CRC32C of data
//! ```
//!
//! where a masked CRC is `((crc >> 15) | (crc << 17)) + 0xa282ead8` (CRC-32C, Castagnoli, from
//! the `crc32c` crate). Each record's data is a protobuf `Event`: field 1 `wall_time` (double),
//! 2 `step` (int64), 3 `file_version` (string, the first event: `brain.Event:2`), 5 `summary`,
//! itself a list (field 1) of `Summary.Value { tag = 1: string, simple_value = 2: float }`.
//! These few fields are encoded by hand; [`read_events`] decodes them back, checking both CRCs
//! of every record, which is how the tests read the files.
//!
//! A run becomes one event per epoch, its step the epoch, holding every numeric metric as
//! `train/NAME`, and one per evaluation holding its numbers as `eval/NAME` at the evaluated
//! epoch. Wall times count from the run's start as far as the records tell it (the status's
//! time minus the training time), so exporting the same records twice gives the same bytes.

use super::RunHistory;
use serde_json::{Map, Value};

/// The `file_version` TensorBoard expects in an event file's first event.
pub const FILE_VERSION: &str = "brain.Event:2";

fn mask(crc: u32) -> u32 {
    crc.rotate_right(15).wrapping_add(0xa282_ead8)
}

fn varint(out: &mut Vec<u8>, mut v: u64) {
    while v >= 0x80 {
        out.push((v as u8) | 0x80);
        v >>= 7;
    }
    out.push(v as u8);
}

fn key(out: &mut Vec<u8>, field: u32, wire: u32) {
    varint(out, u64::from((field << 3) | wire));
}

fn bytes_field(out: &mut Vec<u8>, field: u32, b: &[u8]) {
    key(out, field, 2);
    varint(out, b.len() as u64);
    out.extend_from_slice(b);
}

/// One event of a file.
#[derive(Clone, Debug, PartialEq)]
pub struct Event {
    pub wall_time: f64,
    pub step: i64,
    pub file_version: Option<String>,
    /// `(tag, simple_value)` pairs of its summary.
    pub scalars: Vec<(String, f32)>,
}

impl Event {
    /// The protobuf encoding.
    pub fn encode(&self) -> Vec<u8> {
        let mut out = Vec::new();
        key(&mut out, 1, 1);
        out.extend_from_slice(&self.wall_time.to_le_bytes());
        if self.step != 0 {
            key(&mut out, 2, 0);
            varint(&mut out, self.step as u64);
        }
        if let Some(v) = &self.file_version {
            bytes_field(&mut out, 3, v.as_bytes());
        }
        if !self.scalars.is_empty() {
            let mut summary = Vec::new();
            for (tag, x) in &self.scalars {
                let mut value = Vec::new();
                bytes_field(&mut value, 1, tag.as_bytes());
                key(&mut value, 2, 5);
                value.extend_from_slice(&x.to_le_bytes());
                bytes_field(&mut summary, 1, &value);
            }
            bytes_field(&mut out, 5, &summary);
        }
        out
    }
}

/// Appends `data` as one TFRecord.
pub fn write_record(out: &mut Vec<u8>, data: &[u8]) {
    let len = (data.len() as u64).to_le_bytes();
    out.extend_from_slice(&len);
    out.extend_from_slice(&mask(crc32c::crc32c(&len)).to_le_bytes());
    out.extend_from_slice(data);
    out.extend_from_slice(&mask(crc32c::crc32c(data)).to_le_bytes());
}

/// The numeric fields of `m` but `skip`, as `prefix/NAME`.
fn scalars(prefix: &str, m: &Map<String, Value>, skip: &[&str]) -> Vec<(String, f32)> {
    m.iter()
        .filter(|(k, _)| !skip.contains(&k.as_str()))
        .filter_map(|(k, v)| v.as_f64().map(|x| (format!("{prefix}/{k}"), x as f32)))
        .collect()
}

/// The run's event file, and the start time its name carries.
pub fn event_file(run: &RunHistory, end_unix: u64) -> (Vec<u8>, u64) {
    let secs = |m: &Map<String, Value>| m.get("wall_s").and_then(Value::as_f64).unwrap_or(0.0);
    let trained = run.metrics.last().map_or(0.0, secs);
    let start = (end_unix as f64 - trained).max(0.0).floor();
    let mut out = Vec::new();
    let header = Event {
        wall_time: start,
        step: 0,
        file_version: Some(FILE_VERSION.into()),
        scalars: vec![],
    };
    write_record(&mut out, &header.encode());
    let step = |m: &Map<String, Value>| m.get("epoch").and_then(Value::as_i64).unwrap_or(0);
    for m in &run.metrics {
        let e = Event {
            wall_time: start + secs(m),
            step: step(m),
            file_version: None,
            scalars: scalars("train", m, &["epoch"]),
        };
        write_record(&mut out, &e.encode());
    }
    for m in &run.evals {
        let at = step(m);
        let wall = run
            .metrics
            .iter()
            .find(|x| step(x) == at)
            .map_or(trained, secs);
        let e = Event {
            wall_time: start + wall,
            step: at,
            file_version: None,
            scalars: scalars("eval", m, &["epoch", "eval_seed"]),
        };
        write_record(&mut out, &e.encode());
    }
    (out, start as u64)
}

/// The event file's name TensorBoard looks for (`events.out.tfevents.*`).
pub fn file_name(start_unix: u64) -> String {
    format!("events.out.tfevents.{start_unix}.commnet")
}

fn read_varint(b: &[u8], at: &mut usize) -> Result<u64, String> {
    let mut v = 0u64;
    for shift in (0..64).step_by(7) {
        let byte = *b.get(*at).ok_or("truncated varint")?;
        *at += 1;
        v |= u64::from(byte & 0x7f) << shift;
        if byte < 0x80 {
            return Ok(v);
        }
    }
    Err("varint too long".into())
}

fn take<'a>(b: &'a [u8], at: &mut usize, n: usize) -> Result<&'a [u8], String> {
    let s = b.get(*at..*at + n).ok_or("truncated field")?;
    *at += n;
    Ok(s)
}

/// Calls `f(field, wire, bytes)` for each field of a protobuf message (`bytes` the fixed-size
/// value or the length-delimited payload; varints are passed as their value's 8 LE bytes).
fn fields(
    b: &[u8],
    mut f: impl FnMut(u32, u32, &[u8]) -> Result<(), String>,
) -> Result<(), String> {
    let mut at = 0;
    while at < b.len() {
        let k = read_varint(b, &mut at)?;
        let (field, wire) = ((k >> 3) as u32, (k & 7) as u32);
        match wire {
            0 => f(field, 0, &read_varint(b, &mut at)?.to_le_bytes())?,
            1 => f(field, 1, take(b, &mut at, 8)?)?,
            2 => {
                let n = read_varint(b, &mut at)? as usize;
                f(field, 2, take(b, &mut at, n)?)?
            }
            5 => f(field, 5, take(b, &mut at, 4)?)?,
            w => return Err(format!("unsupported wire type {w}")),
        }
    }
    Ok(())
}

fn arr<const N: usize>(b: &[u8]) -> Result<[u8; N], String> {
    b.try_into().map_err(|_| "bad fixed-size field".to_string())
}

fn decode_event(data: &[u8]) -> Result<Event, String> {
    let mut e = Event {
        wall_time: 0.0,
        step: 0,
        file_version: None,
        scalars: vec![],
    };
    fields(data, |field, _, b| {
        match field {
            1 => e.wall_time = f64::from_le_bytes(arr(b)?),
            2 => e.step = i64::from_le_bytes(arr(b)?),
            3 => e.file_version = Some(String::from_utf8_lossy(b).into_owned()),
            5 => fields(b, |vf, _, vb| {
                if vf == 1 {
                    let (mut tag, mut x) = (String::new(), None);
                    fields(vb, |f, _, bb| {
                        match f {
                            1 => tag = String::from_utf8_lossy(bb).into_owned(),
                            2 => x = Some(f32::from_le_bytes(arr(bb)?)),
                            _ => {}
                        }
                        Ok(())
                    })?;
                    e.scalars
                        .push((tag, x.ok_or("a summary value without simple_value")?));
                }
                Ok(())
            })?,
            _ => {}
        }
        Ok(())
    })?;
    Ok(e)
}

/// Reads an event file back, checking the length's and the data's CRC of every record.
pub fn read_events(bytes: &[u8]) -> Result<Vec<Event>, String> {
    let mut at = 0;
    let mut out = Vec::new();
    while at < bytes.len() {
        let n = bytes.len();
        let head = bytes
            .get(at..at + 12)
            .ok_or(format!("truncated record at byte {at} of {n}"))?;
        let len_bytes = &head[..8];
        let len = u64::from_le_bytes(arr(len_bytes)?) as usize;
        if mask(crc32c::crc32c(len_bytes)) != u32::from_le_bytes(arr(&head[8..])?) {
            return Err(format!("record at byte {at}: length CRC mismatch"));
        }
        let data = bytes
            .get(at + 12..at + 12 + len)
            .ok_or(format!("record at byte {at}: truncated data"))?;
        let crc = bytes
            .get(at + 12 + len..at + 16 + len)
            .ok_or(format!("record at byte {at}: truncated CRC"))?;
        if mask(crc32c::crc32c(data)) != u32::from_le_bytes(arr(crc)?) {
            return Err(format!("record at byte {at}: data CRC mismatch"));
        }
        out.push(decode_event(data)?);
        at += 16 + len;
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_crc_is_castagnolis_and_masked_as_tensorflow_does() {
        // CRC-32C of "123456789" is 0xE3069283 (the standard check value).
        assert_eq!(crc32c::crc32c(b"123456789"), 0xE306_9283);
        assert_eq!(mask(0), 0xa282_ead8);
        assert_eq!(mask(1), (1u32 << 17).wrapping_add(0xa282_ead8));
    }

    #[test]
    fn a_runs_events_read_back_with_their_steps_and_values() {
        let run = super::super::tests::history();
        let (bytes, start) = event_file(&run, 1000);
        assert_eq!(start, 997, "the status time minus the 3 s of training");
        let ev = read_events(&bytes).unwrap();
        assert_eq!(ev.len(), 4);
        assert_eq!(ev[0].file_version.as_deref(), Some(FILE_VERSION));
        assert_eq!(ev[2].step, 2);
        assert_eq!(ev[2].wall_time, 1000.0);
        assert!(ev[2].scalars.contains(&("train/failure".into(), 0.25)));
        assert!(
            ev[2]
                .scalars
                .contains(&("train/curriculum_value".into(), 0.3))
        );
        assert!(
            !ev[1]
                .scalars
                .iter()
                .any(|(t, _)| t == "train/curriculum_value")
        );
        assert!(ev[3].scalars.contains(&("eval/failure".into(), 0.125)));
        assert!(ev[3].scalars.contains(&("eval/episodes".into(), 16.0)));
        assert_eq!(
            bytes,
            event_file(&run, 1000).0,
            "the same records, the same bytes"
        );
    }

    #[test]
    fn a_flipped_byte_fails_its_record_crc() {
        let (mut bytes, _) = event_file(&super::super::tests::history(), 1000);
        let last = bytes.len() - 6;
        bytes[last] ^= 1;
        let e = read_events(&bytes).unwrap_err();
        assert!(e.contains("data CRC mismatch"), "{e}");
        let e = read_events(&bytes[..bytes.len() - 2]).unwrap_err();
        assert!(e.contains("truncated"), "{e}");
    }
}
