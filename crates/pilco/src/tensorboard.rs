//! TensorBoard event files: scalars a run logs as it learns, which
//! `tensorboard --logdir runs/` shows live (every run directory is one run
//! there).
//!
//! A small writer of the format TensorBoard reads: a file named
//! `events.out.tfevents.<seconds>.<name>` of TFRecord records (the
//! payload's length as a little-endian `u64`, its masked CRC-32C, the
//! payload, the payload's masked CRC-32C), each payload a serialised
//! `tensorflow.Event` protocol buffer: the first one names the file
//! version (`brain.Event:2`), every later one holds a wall time, a step
//! and a `Summary` of one scalar (`simple_value`, a 32-bit float). Only
//! the protocol buffer fields these need are encoded (by hand: four
//! field kinds), so the crate needs no protobuf dependency.
//!
//! Each process writing to a run directory opens a new file (a resumed
//! run adds one); TensorBoard reads every event file of a directory in
//! the order of their names.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::time::{SystemTime, UNIX_EPOCH};

use crate::error::{PilcoError, Result};

/// CRC-32C (Castagnoli), the checksum of TFRecord.
const CASTAGNOLI: crc::Crc<u32> = crc::Crc::<u32>::new(&crc::CRC_32_ISCSI);

/// TFRecord's masked CRC: the CRC rotated right by 15 bits plus a constant,
/// so that a CRC over data that holds CRCs stays well distributed.
pub fn masked_crc32c(bytes: &[u8]) -> u32 {
    let crc = CASTAGNOLI.checksum(bytes);
    crc.rotate_right(15).wrapping_add(0xa282_ead8)
}

/// Appends `v` as a protocol-buffer varint.
fn varint(out: &mut Vec<u8>, mut v: u64) {
    while v >= 0x80 {
        out.push((v as u8 & 0x7f) | 0x80);
        v >>= 7;
    }
    out.push(v as u8);
}

/// Appends a length-delimited field (wire type 2).
fn bytes_field(out: &mut Vec<u8>, field: u32, bytes: &[u8]) {
    varint(out, u64::from(field << 3 | 2));
    varint(out, bytes.len() as u64);
    out.extend_from_slice(bytes);
}

/// A serialised `Event` (`wall_time` = 1, `step` = 2, `file_version` = 3,
/// `summary` = 5) of one scalar, or of the file version when `scalar` is
/// `None`.
fn event(wall_time: f64, step: i64, scalar: Option<(&str, f32)>, out: &mut Vec<u8>) {
    out.clear();
    // wall_time: field 1, wire type 1 (64-bit).
    out.push(1 << 3 | 1);
    out.extend_from_slice(&wall_time.to_le_bytes());
    match scalar {
        None => bytes_field(out, 3, b"brain.Event:2"),
        Some((tag, value)) => {
            // step: field 2, varint (an int64, two's complement).
            out.push(2 << 3);
            varint(out, step as u64);
            // Summary.Value: tag = 1, simple_value = 2 (wire type 5, 32-bit).
            let mut v = Vec::with_capacity(tag.len() + 8);
            bytes_field(&mut v, 1, tag.as_bytes());
            v.push(2 << 3 | 5);
            v.extend_from_slice(&value.to_le_bytes());
            // Summary: repeated Value value = 1.
            let mut summary = Vec::with_capacity(v.len() + 2);
            bytes_field(&mut summary, 1, &v);
            bytes_field(out, 5, &summary);
        }
    }
}

/// An open event file.
#[derive(Debug)]
pub struct EventWriter {
    path: PathBuf,
    file: BufWriter<File>,
    buf: Vec<u8>,
}

fn now() -> f64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64())
}

impl EventWriter {
    /// A new event file in `dir`, its name made unique by the time, the
    /// process and a counter; its first record is the file version.
    pub fn create(dir: &Path) -> Result<Self> {
        static COUNTER: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
        let k = COUNTER.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
        let secs = now() as u64;
        let path = dir.join(format!(
            "events.out.tfevents.{secs:010}.pilco.{}.{k}",
            std::process::id()
        ));
        let file = File::create(&path).map_err(PilcoError::io(&path))?;
        let mut w = Self {
            path,
            file: BufWriter::new(file),
            buf: Vec::new(),
        };
        let mut first = Vec::new();
        event(now(), 0, None, &mut first);
        w.record(&first)?;
        w.flush()?;
        Ok(w)
    }

    /// The file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    fn record(&mut self, payload: &[u8]) -> Result<()> {
        let len = (payload.len() as u64).to_le_bytes();
        let mut head = [0u8; 12];
        head[..8].copy_from_slice(&len);
        head[8..].copy_from_slice(&masked_crc32c(&len).to_le_bytes());
        let crc = masked_crc32c(payload).to_le_bytes();
        let r = self
            .file
            .write_all(&head)
            .and_then(|()| self.file.write_all(payload))
            .and_then(|()| self.file.write_all(&crc));
        r.map_err(PilcoError::io(&self.path))
    }

    /// Logs `value` as the scalar `tag` at `step` (a non-finite value is
    /// written as it is; TensorBoard shows NaN and infinities).
    pub fn scalar(&mut self, tag: &str, step: i64, value: f64) -> Result<()> {
        let mut buf = std::mem::take(&mut self.buf);
        event(now(), step, Some((tag, value as f32)), &mut buf);
        let r = self.record(&buf);
        self.buf = buf;
        r
    }

    /// Writes what is buffered to the file.
    pub fn flush(&mut self) -> Result<()> {
        let r = self.file.flush();
        r.map_err(PilcoError::io(&self.path))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Reads the records of a TFRecord file back, checking both CRCs.
    fn records(bytes: &[u8]) -> Vec<Vec<u8>> {
        let mut out = Vec::new();
        let mut at = 0;
        while at < bytes.len() {
            let len_bytes = &bytes[at..at + 8];
            let len = u64::from_le_bytes(len_bytes.try_into().unwrap()) as usize;
            let crc = u32::from_le_bytes(bytes[at + 8..at + 12].try_into().unwrap());
            assert_eq!(crc, masked_crc32c(len_bytes));
            let payload = &bytes[at + 12..at + 12 + len];
            let crc = u32::from_le_bytes(bytes[at + 12 + len..at + 16 + len].try_into().unwrap());
            assert_eq!(crc, masked_crc32c(payload));
            out.push(payload.to_vec());
            at += 16 + len;
        }
        out
    }

    #[test]
    fn crc32c_is_castagnoli_s() {
        // The check value of CRC-32C (RFC 3720, B.4).
        assert_eq!(CASTAGNOLI.checksum(b"123456789"), 0xe306_9283);
    }

    #[test]
    fn varints_are_little_endian_groups_of_seven_bits() {
        let mut v = Vec::new();
        varint(&mut v, 300);
        assert_eq!(v, [0xac, 0x02]);
        v.clear();
        varint(&mut v, (-1i64) as u64);
        assert_eq!(v.len(), 10);
    }

    #[test]
    fn a_scalar_event_encodes_its_fields() {
        let mut out = Vec::new();
        event(1.5, 7, Some(("a/b", 2.0)), &mut out);
        let mut expected = vec![0x09];
        expected.extend_from_slice(&1.5f64.to_le_bytes());
        expected.extend_from_slice(&[0x10, 7]);
        // summary (field 5), 12 bytes: value (field 1), 10 bytes: the tag
        // (5 bytes) and simple_value (5 bytes).
        expected.extend_from_slice(&[0x2a, 12, 0x0a, 10, 0x0a, 3, b'a', b'/', b'b', 0x15]);
        expected.extend_from_slice(&2.0f32.to_le_bytes());
        assert_eq!(out, expected);
    }

    #[test]
    fn a_file_is_the_version_record_then_one_record_per_scalar() {
        let dir = tempfile::tempdir().unwrap();
        let mut w = EventWriter::create(dir.path()).unwrap();
        w.scalar("return/real", 0, -3.0).unwrap();
        w.scalar("return/real", 1, 90.0).unwrap();
        w.flush().unwrap();
        let name = w.path().file_name().unwrap().to_string_lossy().into_owned();
        assert!(name.starts_with("events.out.tfevents."), "{name}");
        let r = records(&std::fs::read(w.path()).unwrap());
        assert_eq!(r.len(), 3);
        assert!(r[0].ends_with(b"brain.Event:2"));
        assert!(r[2].windows(11).any(|x| x == b"return/real"));
        assert!(r[2].ends_with(&90.0f32.to_le_bytes()));
    }
}
