//! The size of the server's SQLite database, read from its files without opening it: the
//! bytes on disk (`rigstream.db` plus its `-wal`) and the bytes of pages in use (the page
//! count less the free list, as of the last commit).
//!
//! In WAL mode the main file's header is only rewritten at a checkpoint, and the WAL file
//! keeps its largest size after one, so neither file size follows what the database holds
//! from one commit to the next. The last valid commit frame of the WAL does: its header
//! carries the database size in pages after that commit, and the newest copy of page 1
//! (in the WAL, else in the main file) carries the free-list count. A frame is valid when its
//! salts match the WAL header's and its cumulative checksum matches, the rule SQLite's own
//! recovery applies, so a frame being written as it is read is not counted.

use std::path::Path;

/// The database file's name in the data dir.
pub const DB_FILE: &str = "rigstream.db";

/// The WAL header's magic: checksums over little-endian words (`…82`) or big-endian (`…83`).
const WAL_MAGIC_LE: u32 = 0x377f_0682;
/// The big-endian variant of [`WAL_MAGIC_LE`].
const WAL_MAGIC_BE: u32 = 0x377f_0683;

/// Bytes of the WAL header and of each frame header.
const WAL_HEADER: usize = 32;
/// Bytes of a WAL frame's header.
const FRAME_HEADER: usize = 24;

/// One reading of the database's size.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct DbSize {
    /// `rigstream.db` plus `rigstream.db-wal` on disk.
    pub file_bytes: u64,
    /// Pages in use (page count less free pages) × page size: what the data occupies.
    pub used_bytes: u64,
}

/// Reads the database of `data_dir` (zero sizes for files that are missing).
pub fn read(data_dir: &Path) -> DbSize {
    let db = std::fs::read(data_dir.join(DB_FILE)).unwrap_or_default();
    let wal = std::fs::read(data_dir.join(format!("{DB_FILE}-wal"))).unwrap_or_default();
    DbSize {
        file_bytes: (db.len() + wal.len()) as u64,
        used_bytes: used_bytes(&db, &wal),
    }
}

/// Bytes of pages in use, from the main file's header and the WAL's valid commits.
fn used_bytes(db: &[u8], wal: &[u8]) -> u64 {
    let Some(page_size) = main_page_size(db).or_else(|| wal_page_size(wal)) else {
        return 0;
    };
    let mut pages = be32(db, 28).map_or(0, u64::from);
    let mut page1: Option<&[u8]> = db.get(..100);
    if let Some(last) = last_commit(wal, page_size) {
        pages = u64::from(last.pages);
        if let Some(p) = last.page1 {
            page1 = Some(p);
        }
    }
    let free = page1.and_then(|p| be32(p, 36)).map_or(0, u64::from);
    pages.saturating_sub(free) * page_size as u64
}

/// The page size of the main file's header (offset 16; 1 means 65,536).
fn main_page_size(db: &[u8]) -> Option<usize> {
    if !db.starts_with(b"SQLite format 3\0") {
        return None;
    }
    let raw = u16::from_be_bytes([*db.get(16)?, *db.get(17)?]);
    Some(if raw == 1 { 65_536 } else { usize::from(raw) }).filter(|&p| p >= 512)
}

/// The page size of the WAL header (offset 8).
fn wal_page_size(wal: &[u8]) -> Option<usize> {
    be32(wal, 8)
        .map(|p| p as usize)
        .filter(|&p| (512..=65_536).contains(&p))
}

/// What the last valid commit of the WAL says.
struct Commit<'a> {
    /// The database size in pages after it.
    pages: u32,
    /// The newest copy of page 1 up to it, when the WAL holds one.
    page1: Option<&'a [u8]>,
}

/// Walks the WAL's frames while their salts and cumulative checksums hold; the last commit
/// frame among them.
fn last_commit(wal: &[u8], page_size: usize) -> Option<Commit<'_>> {
    let big_endian = match be32(wal, 0)? {
        WAL_MAGIC_LE => false,
        WAL_MAGIC_BE => true,
        _ => return None,
    };
    if wal_page_size(wal)? != page_size {
        return None;
    }
    let mut sum = checksum((0, 0), wal.get(..24)?, big_endian);
    if sum != (be32(wal, 24)?, be32(wal, 28)?) {
        return None;
    }
    let salts = (be32(wal, 16)?, be32(wal, 20)?);
    let (mut last, mut page1, mut page1_pending) = (None, None, None);
    let mut at = WAL_HEADER;
    while let Some(frame) = wal.get(at..at + FRAME_HEADER + page_size) {
        let (header, page) = frame.split_at(FRAME_HEADER);
        if (be32(header, 8)?, be32(header, 12)?) != salts {
            break;
        }
        sum = checksum(checksum(sum, &header[..8], big_endian), page, big_endian);
        if sum != (be32(header, 16)?, be32(header, 20)?) {
            break;
        }
        if be32(header, 0)? == 1 {
            page1_pending = Some(page);
        }
        let pages = be32(header, 4)?;
        if pages != 0 {
            last = Some(pages);
            page1 = page1_pending.or(page1);
        }
        at += FRAME_HEADER + page_size;
    }
    last.map(|pages| Commit { pages, page1 })
}

/// SQLite's WAL checksum: over pairs of 32-bit words, `s0 += x0 + s1; s1 += x1 + s0`.
fn checksum(start: (u32, u32), data: &[u8], big_endian: bool) -> (u32, u32) {
    let (mut s0, mut s1) = start;
    for pair in data.chunks_exact(8) {
        let word = |b: &[u8]| {
            let b = [b[0], b[1], b[2], b[3]];
            if big_endian {
                u32::from_be_bytes(b)
            } else {
                u32::from_le_bytes(b)
            }
        };
        s0 = s0.wrapping_add(word(&pair[..4])).wrapping_add(s1);
        s1 = s1.wrapping_add(word(&pair[4..])).wrapping_add(s0);
    }
    (s0, s1)
}

/// A big-endian 32-bit word at `at`.
fn be32(b: &[u8], at: usize) -> Option<u32> {
    Some(u32::from_be_bytes(b.get(at..at + 4)?.try_into().ok()?))
}

/// Bytes of the regular files under `dir` (the asset store), 0 when it is missing.
pub fn dir_bytes(dir: &Path) -> u64 {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return 0;
    };
    entries
        .flatten()
        .filter_map(|e| e.metadata().ok())
        .map(|m| if m.is_dir() { 0 } else { m.len() })
        .sum()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A main file of `pages` pages of 512 bytes with `free` free pages in its header.
    fn main_file(pages: u32, free: u32) -> Vec<u8> {
        let mut db = vec![0u8; 512 * pages as usize];
        db[..16].copy_from_slice(b"SQLite format 3\0");
        db[16..18].copy_from_slice(&512u16.to_be_bytes());
        db[28..32].copy_from_slice(&pages.to_be_bytes());
        db[36..40].copy_from_slice(&free.to_be_bytes());
        db
    }

    /// A WAL of 512-byte pages: `(page number, commit size)` frames, page 1's copies
    /// carrying `free` free pages; each frame checksummed in little-endian words.
    fn wal(frames: &[(u32, u32)], free: u32) -> Vec<u8> {
        let mut w = Vec::new();
        w.extend_from_slice(&WAL_MAGIC_LE.to_be_bytes());
        w.extend_from_slice(&3_007_000u32.to_be_bytes());
        w.extend_from_slice(&512u32.to_be_bytes());
        w.extend_from_slice(&0u32.to_be_bytes());
        w.extend_from_slice(&7u32.to_be_bytes());
        w.extend_from_slice(&9u32.to_be_bytes());
        let mut sum = checksum((0, 0), &w, false);
        w.extend_from_slice(&sum.0.to_be_bytes());
        w.extend_from_slice(&sum.1.to_be_bytes());
        for &(page, commit) in frames {
            let mut header = Vec::new();
            header.extend_from_slice(&page.to_be_bytes());
            header.extend_from_slice(&commit.to_be_bytes());
            let mut data = vec![0u8; 512];
            data[36..40].copy_from_slice(&free.to_be_bytes());
            sum = checksum(checksum(sum, &header, false), &data, false);
            header.extend_from_slice(&7u32.to_be_bytes());
            header.extend_from_slice(&9u32.to_be_bytes());
            header.extend_from_slice(&sum.0.to_be_bytes());
            header.extend_from_slice(&sum.1.to_be_bytes());
            w.extend_from_slice(&header);
            w.extend_from_slice(&data);
        }
        w
    }

    #[test]
    fn the_main_file_alone_counts_its_pages_less_the_free_list() {
        assert_eq!(used_bytes(&main_file(10, 3), &[]), 7 * 512);
        assert_eq!(used_bytes(&[], &[]), 0);
        assert_eq!(used_bytes(b"not a database", &[]), 0);
    }

    #[test]
    fn the_last_valid_commit_of_the_wal_sets_the_size_and_a_torn_frame_does_not() {
        let db = main_file(4, 0);
        // Two commits: 6 pages, then 9 pages with page 1 (2 free pages) in the second.
        let w = wal(&[(2, 0), (5, 6), (1, 0), (9, 9)], 2);
        assert_eq!(used_bytes(&db, &w), (9 - 2) * 512);
        // Frames after the last commit that never committed change nothing.
        let uncommitted = wal(&[(2, 0), (5, 6), (7, 0)], 2);
        assert_eq!(used_bytes(&db, &uncommitted), 6 * 512);
        // A damaged frame ends the walk: the commit before it stands.
        let mut torn = w.clone();
        let third_page = WAL_HEADER + 2 * (FRAME_HEADER + 512) + FRAME_HEADER + 100;
        torn[third_page] ^= 1;
        assert_eq!(used_bytes(&db, &torn), 6 * 512);
        // A half-written last frame is not read.
        assert_eq!(used_bytes(&db, &w[..w.len() - 10]), 6 * 512);
    }
}
