//! A bounded walk over an MCAP file's records: the one reader of
//! recordings (`replay`, `replay --reexecute`, `plot`).
//!
//! The mcap crate's readers trust the lengths a file states: a chunk's
//! `uncompressed_size` becomes an allocation before a byte is decompressed,
//! and records inside a chunk are read without a length limit, so one
//! damaged byte can ask for exabytes ("memory allocation of
//! 3026418961488020498 bytes failed"). Here every length is checked against
//! what is left of the file (or of the chunk) and against
//! [`MAX_CHUNK_BYTES`] before anything is allocated; chunks are
//! decompressed here (zstd with a bounded output, or none) and their CRC is
//! checked; record bodies go through `mcap::parse_record` on slices that
//! already hold them. Damage ends the walk with a [`FileEnd::Damaged`]
//! naming the byte offset, after the records before it were visited.
//!
//! Only the data section's records are visited: the summary repeats what
//! the data section holds. The data-end record's CRC of the data section
//! is checked; then the summary section is walked (lengths bounded), its
//! CRC in the footer checked, and the closing magic must end the file.
//!
//! ```
//! use apprentice_recorder::walk::{FileEnd, walk};
//! // The magic, then nothing: a truncated file.
//! let end = walk(mcap::MAGIC, |_, _| Ok::<(), ()>(())).unwrap();
//! assert!(matches!(end, FileEnd::Damaged { .. }));
//! ```

use std::fmt;

use mcap::records::{ChunkHeader, Record, op};
use serde::Serialize;

/// The largest chunk (uncompressed) a recording may hold, bytes. The
/// recorder writes 1 MiB chunks (`mcap::WriteOptions::DEFAULT_CHUNK_SIZE`);
/// a chunk holds at least one whole message, and the largest, a camera
/// frame, is under 1 MiB.
pub const MAX_CHUNK_BYTES: u64 = 64 << 20;

/// Where in the file a record is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct Where {
    /// Byte offset of the top-level record (the chunk, for a record inside
    /// one).
    pub offset: u64,
    /// Whether the record is inside the chunk at `offset`.
    pub in_chunk: bool,
}

impl fmt::Display for Where {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.in_chunk {
            write!(f, "in the chunk at byte offset {}", self.offset)
        } else {
            write!(f, "at byte offset {}", self.offset)
        }
    }
}

/// How the file ended.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
#[serde(tag = "end", rename_all = "snake_case")]
pub enum FileEnd {
    /// Read to its data-end record.
    Complete,
    /// Reading stopped early; the records before were visited.
    Damaged {
        /// Where.
        at: Where,
        /// Why (truncated, bad chunk, ...).
        reason: String,
    },
}

impl fmt::Display for FileEnd {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Complete => write!(f, "complete"),
            Self::Damaged { at, reason } => write!(f, "damaged {at}: {reason}"),
        }
    }
}

/// A record kind's name, for messages.
pub fn record_name(opcode: u8) -> &'static str {
    match opcode {
        op::HEADER => "header",
        op::FOOTER => "footer",
        op::SCHEMA => "schema",
        op::CHANNEL => "channel",
        op::MESSAGE => "message",
        op::CHUNK => "chunk",
        op::MESSAGE_INDEX => "message index",
        op::CHUNK_INDEX => "chunk index",
        op::ATTACHMENT => "attachment",
        op::METADATA => "metadata",
        op::DATA_END => "data end",
        _ => "other",
    }
}

/// Record kinds the walk parses and visits; the rest (indexes, statistics,
/// unknown opcodes) are skipped by their length.
fn visited(opcode: u8) -> bool {
    matches!(
        opcode,
        op::SCHEMA | op::CHANNEL | op::MESSAGE | op::ATTACHMENT | op::METADATA
    )
}

/// Checks the length prefixes of a record's strings and maps against its
/// body before `mcap::parse_record` sees it: the parser reserves a
/// string's stated length (up to 4 GiB) before it reads it.
fn check_strings(opcode: u8, body: &[u8]) -> Result<(), String> {
    struct Cursor<'a>(&'a [u8], usize);
    impl Cursor<'_> {
        fn skip(&mut self, n: u64) -> Result<(), String> {
            let left = (self.0.len() - self.1) as u64;
            if n > left {
                return Err(format!(
                    "a field of {n} bytes at record byte {}, {left} left",
                    self.1
                ));
            }
            self.1 += n as usize;
            Ok(())
        }
        fn u32(&mut self) -> Result<u32, String> {
            let at = self.1;
            self.skip(4)?;
            Ok(u32::from_le_bytes([
                self.0[at],
                self.0[at + 1],
                self.0[at + 2],
                self.0[at + 3],
            ]))
        }
        fn string(&mut self) -> Result<(), String> {
            let n = self.u32()?;
            self.skip(u64::from(n))
        }
        fn map(&mut self) -> Result<(), String> {
            let n = u64::from(self.u32()?);
            let end = self.1 as u64 + n;
            if end > self.0.len() as u64 {
                return Err(format!("a map of {n} bytes at record byte {}", self.1));
            }
            while (self.1 as u64) < end {
                self.string()?;
                self.string()?;
            }
            Ok(())
        }
    }
    let mut c = Cursor(body, 0);
    match opcode {
        op::SCHEMA => {
            c.skip(2)?;
            c.string()?;
            c.string()
        }
        op::CHANNEL => {
            c.skip(4)?;
            c.string()?;
            c.string()?;
            c.map()
        }
        op::METADATA => {
            c.string()?;
            c.map()
        }
        op::ATTACHMENT => {
            c.skip(16)?;
            c.string()?;
            c.string()
        }
        _ => Ok(()),
    }
}

/// Parses a visited record's body (lengths checked first).
fn parse(opcode: u8, body: &[u8]) -> Result<Record<'_>, String> {
    check_strings(opcode, body)
        .map_err(|e| format!("damaged {} record: {e}", record_name(opcode)))?;
    mcap::parse_record(opcode, body)
        .map_err(|e| format!("unreadable {} record: {e}", record_name(opcode)))
}

/// One record header: opcode and body, if `rest` holds them whole.
fn split_record(rest: &[u8]) -> Result<(u8, &[u8], usize), String> {
    if rest.len() < 9 {
        return Err(format!(
            "{} bytes left, a record header needs 9 (truncated)",
            rest.len()
        ));
    }
    let opcode = rest[0];
    let mut len_bytes = [0u8; 8];
    len_bytes.copy_from_slice(&rest[1..9]);
    let len = u64::from_le_bytes(len_bytes);
    let avail = (rest.len() - 9) as u64;
    if len > avail {
        return Err(format!(
            "a {} record of {len} bytes, only {avail} bytes left (truncated or damaged)",
            record_name(opcode)
        ));
    }
    let len = len as usize;
    Ok((opcode, &rest[9..9 + len], 9 + len))
}

/// Walks the data section of `buf` (a whole MCAP file, magic included) and
/// calls `visit` with every schema, channel, message, attachment and
/// metadata record, top level and inside chunks, in file order. Stops at
/// the first error `visit` returns (that error is returned).
///
/// # Errors
/// Only `visit`'s. A file that is not MCAP, truncated or damaged ends the
/// walk with [`FileEnd::Damaged`] (the caller decides whether a file with
/// nothing readable is an error).
pub fn walk<E>(
    buf: &[u8],
    mut visit: impl FnMut(Record<'_>, Where) -> Result<(), E>,
) -> Result<FileEnd, E> {
    if buf.len() < mcap::MAGIC.len() || !buf.starts_with(mcap::MAGIC) {
        return Ok(FileEnd::Damaged {
            at: Where {
                offset: 0,
                in_chunk: false,
            },
            reason: "the file does not start with the MCAP magic bytes".into(),
        });
    }
    let mut off = mcap::MAGIC.len();
    loop {
        let at = Where {
            offset: off as u64,
            in_chunk: false,
        };
        let damaged = |reason: String| Ok(FileEnd::Damaged { at, reason });
        let rest = &buf[off..];
        if rest.is_empty() {
            return damaged(
                "the file ends without its data-end record and summary (truncated: a killed recording?)"
                    .into(),
            );
        }
        let (opcode, body, used) = match split_record(rest) {
            Ok(r) => r,
            Err(reason) => return damaged(reason),
        };
        off += used;
        match opcode {
            op::DATA_END => {
                return Ok(match data_end(buf, body, at) {
                    FileEnd::Complete => summary_end(buf, off),
                    damaged => damaged,
                });
            }
            op::FOOTER => return damaged("a footer before the data-end record".into()),
            op::CHUNK => {
                if let Err(reason) = walk_chunk(body, at, &mut visit)? {
                    return Ok(FileEnd::Damaged {
                        at: Where {
                            in_chunk: true,
                            ..at
                        },
                        reason,
                    });
                }
            }
            o if visited(o) => match parse(o, body) {
                Ok(rec) => visit(rec, at)?,
                Err(reason) => return damaged(reason),
            },
            _ => {}
        }
    }
}

/// The data-end record at `at` (body `body`): its CRC of everything
/// before it (magic included), when the writer computed one (non-zero).
fn data_end(buf: &[u8], body: &[u8], at: Where) -> FileEnd {
    let Some(saved) = body
        .get(..4)
        .map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    else {
        return FileEnd::Damaged {
            at,
            reason: format!("a data-end record of {} bytes, it needs 4", body.len()),
        };
    };
    if saved != 0 {
        let crc = crc32fast::hash(&buf[..at.offset as usize]);
        if crc != saved {
            return FileEnd::Damaged {
                at,
                reason: format!(
                    "the data section's CRC is {crc:#010x}, the data-end record claims {saved:#010x}: damaged before this offset (the records read may hold the damage)"
                ),
            };
        }
    }
    FileEnd::Complete
}

/// After the data-end record (at `off`): the summary section's records
/// (lengths bounded, not visited), the footer with its CRC of the summary
/// (when the writer computed one), and the closing magic, which must end
/// the file. The data section was whole, so its records stand; damage here
/// is still reported (a file that was copied short, or altered after it was
/// written).
fn summary_end(buf: &[u8], mut off: usize) -> FileEnd {
    loop {
        let at = Where {
            offset: off as u64,
            in_chunk: false,
        };
        let damaged = |reason: String| FileEnd::Damaged { at, reason };
        let rest = &buf[off..];
        if rest.is_empty() {
            return damaged("the file ends in the summary section, before its footer".into());
        }
        let (opcode, body, used) = match split_record(rest) {
            Ok(r) => r,
            Err(reason) => return damaged(format!("in the summary section: {reason}")),
        };
        off += used;
        if opcode != op::FOOTER {
            continue;
        }
        // Footer: summary_start u64, summary_offset_start u64, summary_crc u32.
        let Some(f) = body.get(..20) else {
            return damaged(format!("a footer of {} bytes, it needs 20", body.len()));
        };
        let summary_start = u64::from_le_bytes(f[..8].try_into().unwrap_or_default()) as usize;
        let saved = u32::from_le_bytes(f[16..20].try_into().unwrap_or_default());
        // The CRC covers the summary section up to the footer's
        // summary_offset_start field, inclusive.
        let crc_end = at.offset as usize + 1 + 8 + 16;
        if saved != 0 {
            if summary_start == 0 || summary_start > crc_end {
                return damaged(format!(
                    "the footer's summary_start {summary_start} is not in the summary section"
                ));
            }
            let crc = crc32fast::hash(&buf[summary_start..crc_end]);
            if crc != saved {
                return damaged(format!(
                    "the summary section's CRC is {crc:#010x}, the footer claims {saved:#010x}: the index after the data is damaged (the data section itself is whole)"
                ));
            }
        }
        let tail = &buf[off..];
        return if tail == mcap::MAGIC {
            FileEnd::Complete
        } else {
            FileEnd::Damaged {
                at: Where {
                    offset: off as u64,
                    in_chunk: false,
                },
                reason: format!(
                    "the file should end with the 8 MCAP magic bytes after its footer; it has {} byte(s){}",
                    tail.len(),
                    if tail.len() == mcap::MAGIC.len() {
                        " that differ"
                    } else {
                        ""
                    }
                ),
            }
        };
    }
}

/// The fixed part of a chunk header, bytes: start and end time, the
/// uncompressed size and CRC, then the compression string's length.
const CHUNK_HEADER_FIXED: usize = 8 + 8 + 8 + 4 + 4;

/// Decompresses the chunk `body` (bounded) and visits its records.
/// `Ok(Err(reason))`: the chunk is damaged; records before the damage were
/// visited.
fn walk_chunk<E>(
    body: &[u8],
    at: Where,
    visit: &mut impl FnMut(Record<'_>, Where) -> Result<(), E>,
) -> Result<Result<(), String>, E> {
    let (header, data) = match chunk_parts(body) {
        Ok(p) => p,
        Err(reason) => return Ok(Err(reason)),
    };
    let owned;
    let records: &[u8] = match header.compression.as_str() {
        "" => {
            if data.len() as u64 != header.uncompressed_size {
                return Ok(Err(format!(
                    "an uncompressed chunk of {} bytes that claims {}",
                    data.len(),
                    header.uncompressed_size
                )));
            }
            data
        }
        "zstd" => {
            // Bounded: the output buffer is the stated size (checked
            // against MAX_CHUNK_BYTES), and more output is an error.
            match zstd::bulk::decompress(data, header.uncompressed_size as usize) {
                Ok(v) if v.len() as u64 == header.uncompressed_size => {
                    owned = v;
                    &owned
                }
                Ok(v) => {
                    return Ok(Err(format!(
                        "the chunk decompresses to {} bytes, it claims {}",
                        v.len(),
                        header.uncompressed_size
                    )));
                }
                Err(e) => return Ok(Err(format!("the chunk does not decompress: {e}"))),
            }
        }
        other => {
            return Ok(Err(format!(
                "chunk compression {other:?} is not supported (zstd or none)"
            )));
        }
    };
    if header.uncompressed_crc != 0 {
        let crc = crc32fast::hash(records);
        if crc != header.uncompressed_crc {
            return Ok(Err(format!(
                "the chunk's CRC is {crc:#010x}, it claims {:#010x} (damaged)",
                header.uncompressed_crc
            )));
        }
    }
    let inside = Where {
        in_chunk: true,
        ..at
    };
    let mut off = 0;
    while off < records.len() {
        let (opcode, rec_body, used) = match split_record(&records[off..]) {
            Ok(r) => r,
            Err(reason) => return Ok(Err(format!("at chunk byte {off}: {reason}"))),
        };
        if visited(opcode) {
            match parse(opcode, rec_body) {
                Ok(rec) => visit(rec, inside)?,
                Err(reason) => return Ok(Err(format!("at chunk byte {off}: {reason}"))),
            }
        }
        off += used;
    }
    Ok(Ok(()))
}

/// The chunk's header and compressed data, every length checked.
fn chunk_parts(body: &[u8]) -> Result<(ChunkHeader, &[u8]), String> {
    let u64_at = |i: usize| {
        let mut b = [0u8; 8];
        b.copy_from_slice(&body[i..i + 8]);
        u64::from_le_bytes(b)
    };
    let u32_at = |i: usize| {
        let mut b = [0u8; 4];
        b.copy_from_slice(&body[i..i + 4]);
        u32::from_le_bytes(b)
    };
    if body.len() < CHUNK_HEADER_FIXED {
        return Err(format!(
            "a chunk of {} bytes, its header alone needs {CHUNK_HEADER_FIXED}",
            body.len()
        ));
    }
    let uncompressed_size = u64_at(16);
    if uncompressed_size > MAX_CHUNK_BYTES {
        return Err(format!(
            "the chunk claims {uncompressed_size} uncompressed bytes, over the {MAX_CHUNK_BYTES}-byte limit (damaged)"
        ));
    }
    let compression_len = u32_at(28) as usize;
    let after_name = CHUNK_HEADER_FIXED + compression_len;
    if body.len() < after_name + 8 {
        return Err(format!(
            "the chunk's compression name claims {compression_len} bytes, the chunk has {}",
            body.len()
        ));
    }
    let compression = std::str::from_utf8(&body[CHUNK_HEADER_FIXED..after_name])
        .map_err(|_| "the chunk's compression name is not UTF-8".to_string())?
        .to_owned();
    let compressed_size = u64_at(after_name);
    let data = &body[after_name + 8..];
    if compressed_size > data.len() as u64 {
        return Err(format!(
            "the chunk claims {compressed_size} compressed bytes, it holds {}",
            data.len()
        ));
    }
    Ok((
        ChunkHeader {
            message_start_time: u64_at(0),
            message_end_time: u64_at(8),
            uncompressed_size,
            uncompressed_crc: u32_at(24),
            compression,
            compressed_size,
        },
        &data[..compressed_size as usize],
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::BTreeMap;
    use std::io::Cursor;

    /// A small recording: one channel, `n` messages, zstd chunks, metadata.
    fn file(n: u64, compression: Option<mcap::Compression>) -> Vec<u8> {
        let mut w = mcap::WriteOptions::new()
            .compression(compression)
            .chunk_size(Some(256))
            .create(Cursor::new(Vec::new()))
            .unwrap();
        let schema = w.add_schema("s", "jsonschema", b"{}").unwrap();
        let ch = w
            .add_channel(schema, "/t", "json", &BTreeMap::new())
            .unwrap();
        w.write_metadata(&mcap::records::Metadata {
            name: "m".into(),
            metadata: BTreeMap::from([("k".into(), "v".into())]),
        })
        .unwrap();
        for i in 0..n {
            w.write_to_known_channel(
                &mcap::records::MessageHeader {
                    channel_id: ch,
                    sequence: i as u32,
                    log_time: i,
                    publish_time: i,
                },
                &[i as u8; 40],
            )
            .unwrap();
        }
        w.finish().unwrap();
        w.into_inner().into_inner()
    }

    fn count(buf: &[u8]) -> (u64, u64, FileEnd) {
        let (mut messages, mut metadata) = (0, 0);
        let end = walk(buf, |r, _| {
            match r {
                Record::Message { .. } => messages += 1,
                Record::Metadata(_) => metadata += 1,
                _ => {}
            }
            Ok::<(), ()>(())
        })
        .unwrap();
        (messages, metadata, end)
    }

    #[test]
    fn a_whole_file_is_read_to_its_end_with_or_without_compression() {
        for c in [None, Some(mcap::Compression::Zstd)] {
            let (m, md, end) = count(&file(50, c));
            assert_eq!((m, md, end), (50, 1, FileEnd::Complete));
        }
    }

    #[test]
    fn every_truncation_ends_damaged_after_the_messages_before_it() {
        let buf = file(50, Some(mcap::Compression::Zstd));
        let mut last = 0;
        for len in 0..buf.len() {
            let (m, _, end) = count(&buf[..len]);
            assert!(m >= last || len < 8, "fewer messages at {len}");
            last = m;
            // Only the whole file is complete: a cut in the summary, the
            // footer or the closing magic is damage too.
            let FileEnd::Damaged { reason, .. } = end else {
                panic!("{len} of {} bytes read as complete", buf.len())
            };
            assert!(!reason.is_empty());
        }
        assert_eq!(last, 50);
        assert_eq!(count(&buf).2, FileEnd::Complete);
    }

    #[test]
    fn a_flipped_byte_after_the_data_section_is_reported_with_the_data_kept() {
        let buf = file(50, Some(mcap::Compression::Zstd));
        let summary = find(&buf, op::DATA_END) + 9 + 4;
        let mut reported = 0;
        for i in summary..buf.len() {
            let mut b = buf.clone();
            b[i] ^= 0x20;
            let (m, _, end) = count(&b);
            assert_eq!(m, 50, "byte {i}: the data section is whole");
            if matches!(end, FileEnd::Damaged { .. }) {
                reported += 1;
            }
        }
        // Every byte of the summary up to the footer's CRC field is under
        // the CRC; the CRC itself and the magic are checked directly.
        let n = buf.len() - summary;
        assert_eq!(reported, n, "{reported} of {n} flipped bytes reported");
        // Bytes after the closing magic are damage.
        let mut long = buf.clone();
        long.extend_from_slice(b"extra");
        assert!(matches!(count(&long).2, FileEnd::Damaged { .. }));
    }

    #[test]
    fn a_chunk_claiming_exabytes_is_damage_not_an_allocation() {
        let mut buf = file(50, Some(mcap::Compression::Zstd));
        // The first chunk's uncompressed_size, after its opcode and length.
        let off = find(&buf, op::CHUNK);
        buf[off + 9 + 16..off + 9 + 24]
            .copy_from_slice(&3_026_418_961_488_020_498u64.to_le_bytes());
        let (m, _, end) = count(&buf);
        assert_eq!(m, 0);
        let FileEnd::Damaged { at, reason } = end else {
            panic!("{end:?}")
        };
        assert_eq!(at.offset, off as u64);
        assert!(reason.contains("over the"), "{reason}");
    }

    #[test]
    fn any_single_flipped_byte_is_read_or_reported_never_a_panic() {
        let buf = file(30, Some(mcap::Compression::Zstd));
        for i in 0..buf.len() {
            for flip in [0x01u8, 0x80, 0xff] {
                let mut b = buf.clone();
                b[i] ^= flip;
                let _ = count(&b);
            }
        }
    }

    #[test]
    fn a_flipped_byte_anywhere_in_the_data_section_is_reported() {
        let buf = file(30, Some(mcap::Compression::Zstd));
        // The data-end record: the last data-section record.
        let off = find(&buf, op::DATA_END);
        let mut reported = 0;
        for i in 0..off {
            let mut b = buf.clone();
            b[i] ^= 0x10;
            let (_, _, end) = count(&b);
            assert!(
                matches!(end, FileEnd::Damaged { .. }),
                "byte {i} of {off} flipped: {end:?}"
            );
            reported += 1;
        }
        assert!(reported > 100);
        assert_eq!(count(&buf).2, FileEnd::Complete);
    }

    /// Offset of the first top-level record of `opcode`.
    fn find(buf: &[u8], opcode: u8) -> usize {
        let mut off = mcap::MAGIC.len();
        loop {
            let (o, _, used) = split_record(&buf[off..]).unwrap();
            if o == opcode {
                return off;
            }
            off += used;
        }
    }

    #[test]
    fn a_string_claiming_gigabytes_is_damage_not_a_reservation() {
        let mut buf = file(5, None);
        let off = find(&buf, op::METADATA);
        // The metadata's name length, the body's first field.
        buf[off + 9..off + 13].copy_from_slice(&u32::MAX.to_le_bytes());
        let (m, md, end) = count(&buf);
        assert_eq!(md, 0);
        let FileEnd::Damaged { at, reason } = end else {
            panic!("{end:?}")
        };
        assert_eq!(at.offset, off as u64);
        assert!(reason.contains("damaged metadata record"), "{reason}");
        assert!(m <= 5);
    }

    #[test]
    fn a_visit_error_stops_the_walk_and_is_returned() {
        let buf = file(10, None);
        let mut seen = 0;
        let r = walk(&buf, |rec, _| {
            if matches!(rec, Record::Message { .. }) {
                seen += 1;
                if seen == 3 {
                    return Err("stop");
                }
            }
            Ok(())
        });
        assert_eq!(r, Err("stop"));
        assert_eq!(seen, 3);
    }
}
