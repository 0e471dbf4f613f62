//! Small JSON files wrapped in a version envelope:
//! `{"format_version": 1, "<key>": <payload>}`.
//!
//! The version comes first and is checked before the payload is looked at,
//! so a file from a newer build is reported as such instead of as a
//! confusing "unknown field" error (or, worse, half-understood).

use std::fs;
use std::path::Path;

use std::fmt;
use std::marker::PhantomData;

use serde::de::{DeserializeOwned, DeserializeSeed, Deserializer, IgnoredAny, MapAccess, Visitor};
use serde::ser::SerializeMap;
use serde::{Serialize, Serializer};
use serde_json::Value;

use super::FORMAT_VERSION;
use super::atomic::atomic_write;
use super::error::{Result, RunError};

/// Atomically writes `{"format_version": FORMAT_VERSION, key: payload}`,
/// pretty-printed with a trailing newline.
pub(crate) fn write_versioned<T: Serialize + ?Sized>(
    path: &Path,
    key: &str,
    payload: &T,
) -> Result<()> {
    let envelope = EnvelopeOut { key, payload };
    let mut bytes = serde_json::to_vec_pretty(&envelope)
        .map_err(|e| RunError::corrupt(path, format!("refusing to write: {e}")))?;
    bytes.push(b'\n');
    atomic_write(path, &bytes)
}

/// Serialises as `{"format_version": .., key: payload}`, in that order and
/// keeping the payload's own field order, so the file reads naturally.
struct EnvelopeOut<'a, T: ?Sized> {
    key: &'a str,
    payload: &'a T,
}

impl<T: Serialize + ?Sized> Serialize for EnvelopeOut<'_, T> {
    fn serialize<S: Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        let mut map = s.serialize_map(Some(2))?;
        map.serialize_entry("format_version", &FORMAT_VERSION)?;
        map.serialize_entry(self.key, self.payload)?;
        map.end()
    }
}

/// Reads the file, checks it is a JSON object with a supported
/// `format_version`, and returns the raw bytes and the parsed object.
fn read_checked(path: &Path) -> Result<(Vec<u8>, serde_json::Map<String, Value>)> {
    let bytes = fs::read(path).map_err(|e| RunError::io_or_not_found(path, e))?;
    let value: Value = serde_json::from_slice(&bytes)
        .map_err(|e| RunError::corrupt(path, format!("not valid JSON: {e}")))?;
    let Value::Object(obj) = value else {
        return Err(RunError::corrupt(path, "expected a JSON object"));
    };
    let found = match obj.get("format_version") {
        None => return Err(RunError::corrupt(path, "no format_version")),
        Some(v) => v
            .as_u64()
            .and_then(|n| u32::try_from(n).ok())
            .ok_or_else(|| {
                RunError::corrupt(path, format!("format_version is not a version number: {v}"))
            })?,
    };
    if found > FORMAT_VERSION {
        return Err(RunError::NewerFormat {
            path: path.to_path_buf(),
            found,
            supported: FORMAT_VERSION,
        });
    }
    if found < FORMAT_VERSION {
        return Err(RunError::OlderFormat {
            path: path.to_path_buf(),
            found,
            supported: FORMAT_VERSION,
        });
    }
    Ok((bytes, obj))
}

/// The payload under `key`, as raw JSON, after the version check.
pub(crate) fn read_versioned_value(path: &Path, key: &str) -> Result<Value> {
    let (_, mut obj) = read_checked(path)?;
    obj.remove(key)
        .ok_or_else(|| RunError::corrupt(path, format!("no {key}")))
}

/// The payload under `key`, deserialised as `T`, after the version check.
///
/// The payload is deserialised from the original text (not from a
/// `serde_json::Value`) so that serde's message carries a line and column,
/// e.g. ``config: unknown field `foo`, expected ... at line 4 column 9``.
pub(crate) fn read_versioned<T: DeserializeOwned>(path: &Path, key: &str) -> Result<T> {
    let (bytes, obj) = read_checked(path)?;
    if !obj.contains_key(key) {
        return Err(RunError::corrupt(path, format!("no {key}")));
    }
    let mut de = serde_json::Deserializer::from_slice(&bytes);
    let payload = EntrySeed::<T> {
        key,
        _t: PhantomData,
    }
    .deserialize(&mut de)
    .and_then(|p| de.end().map(|()| p))
    .map_err(|e| RunError::corrupt(path, format!("{key}: {e}")))?;
    payload.ok_or_else(|| RunError::corrupt(path, format!("no {key}")))
}

/// Deserialises the entry named `key` of a JSON object as `T`, skipping
/// every other entry.
struct EntrySeed<'k, T> {
    key: &'k str,
    _t: PhantomData<T>,
}

impl<'de, T: DeserializeOwned> DeserializeSeed<'de> for EntrySeed<'_, T> {
    type Value = Option<T>;

    fn deserialize<D: Deserializer<'de>>(self, d: D) -> std::result::Result<Option<T>, D::Error> {
        d.deserialize_map(self)
    }
}

impl<'de, T: DeserializeOwned> Visitor<'de> for EntrySeed<'_, T> {
    type Value = Option<T>;

    fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
        write!(f, "a JSON object with a `{}` entry", self.key)
    }

    fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> std::result::Result<Option<T>, A::Error> {
        let mut found = None;
        while let Some(k) = map.next_key::<String>()? {
            if k == self.key {
                found = Some(map.next_value::<T>()?);
            } else {
                map.next_value::<IgnoredAny>()?;
            }
        }
        Ok(found)
    }
}
