//! The zip container of a `torch.save` file: the central directory, stored entries only.
//!
//! `torch.save` writes every entry uncompressed (method 0), so a reader needs no inflate: an
//! entry is a byte range of the file. Compressed or encrypted entries are refused by name;
//! zip64 records (archives or entries past 4 GiB, as a LARGE checkpoint with its optimizer
//! state would be) are followed. Each entry's CRC-32 (`torch.save` writes them) is checked by
//! [`verify`] for the entries a reader uses: a flipped bit inside a tensor's data would
//! otherwise load as a wrong weight, and the optimizer state is never read.

use std::collections::BTreeMap;
use std::ops::Range;

use super::PthError;

const EOCD_SIGNATURE: u32 = 0x0605_4b50;
const CENTRAL_SIGNATURE: u32 = 0x0201_4b50;
const LOCAL_SIGNATURE: u32 = 0x0403_4b50;
const EOCD_LEN: usize = 22;
const ZIP64_LOCATOR_SIGNATURE: u32 = 0x0706_4b50;
const ZIP64_EOCD_SIGNATURE: u32 = 0x0606_4b50;
const ZIP64_EXTRA_ID: u16 = 0x0001;
/// The 32-bit field value meaning "see the zip64 record".
const SATURATED: u32 = u32::MAX;

fn zip_err(problem: impl Into<String>) -> PthError {
    PthError::Zip {
        problem: problem.into(),
    }
}

fn u16_at(b: &[u8], at: usize) -> Result<u16, PthError> {
    b.get(at..at.wrapping_add(2))
        .and_then(|s| s.try_into().ok())
        .map(u16::from_le_bytes)
        .ok_or_else(|| zip_err(format!("truncated record at byte {at}")))
}

fn u32_at(b: &[u8], at: usize) -> Result<u32, PthError> {
    b.get(at..at.wrapping_add(4))
        .and_then(|s| s.try_into().ok())
        .map(u32::from_le_bytes)
        .ok_or_else(|| zip_err(format!("truncated record at byte {at}")))
}

fn u64_at(b: &[u8], at: usize) -> Result<u64, PthError> {
    b.get(at..at.wrapping_add(8))
        .and_then(|s| s.try_into().ok())
        .map(u64::from_le_bytes)
        .ok_or_else(|| zip_err(format!("truncated record at byte {at}")))
}

fn to_usize(v: impl TryInto<usize>) -> usize {
    v.try_into().unwrap_or(usize::MAX)
}

/// Entry count, directory size and directory offset, from the zip64 record when the classic
/// one is saturated.
fn directory(file: &[u8], eocd: usize) -> Result<(usize, usize, usize), PthError> {
    let count = u16_at(file, eocd + 10)?;
    let size = u32_at(file, eocd + 12)?;
    let start = u32_at(file, eocd + 16)?;
    if count != u16::MAX && size != SATURATED && start != SATURATED {
        return Ok((usize::from(count), to_usize(size), to_usize(start)));
    }
    let locator = eocd
        .checked_sub(20)
        .filter(|&at| u32_at(file, at).is_ok_and(|s| s == ZIP64_LOCATOR_SIGNATURE))
        .ok_or_else(|| zip_err("saturated directory record without a zip64 locator"))?;
    let record = to_usize(u64_at(file, locator + 8)?);
    if record >= locator || u32_at(file, record)? != ZIP64_EOCD_SIGNATURE {
        return Err(zip_err("zip64 locator points to no zip64 record"));
    }
    Ok((
        to_usize(u64_at(file, record + 32)?),
        to_usize(u64_at(file, record + 40)?),
        to_usize(u64_at(file, record + 48)?),
    ))
}

/// Replaces each saturated field, in order, by the next u64 of the zip64 extra field.
fn zip64_fields(extra: &[u8], fields: &mut [(&mut usize, bool)]) -> Result<(), PthError> {
    if fields.iter().all(|(_, saturated)| !saturated) {
        return Ok(());
    }
    let mut at = 0;
    while at + 4 <= extra.len() {
        let id = u16_at(extra, at)?;
        let len = usize::from(u16_at(extra, at + 2)?);
        if id == ZIP64_EXTRA_ID {
            let mut field_at = at + 4;
            for (value, saturated) in fields.iter_mut() {
                if *saturated {
                    if field_at + 8 > at + 4 + len {
                        return Err(zip_err("zip64 extra field is too short"));
                    }
                    **value = to_usize(u64_at(extra, field_at)?);
                    field_at += 8;
                }
            }
            return Ok(());
        }
        at += 4 + len;
    }
    Err(zip_err("saturated entry sizes without a zip64 extra field"))
}

/// One stored entry: where its data is, and the CRC-32 the directory records for it.
#[derive(Clone, Debug, PartialEq, Eq)]
pub(crate) struct ZipEntry {
    /// Byte range of the data in the file.
    pub(crate) data: Range<usize>,
    /// The directory's CRC-32 of the data.
    pub(crate) crc: u32,
}

/// Every entry's name, the byte range of its (stored) data in `file` and its CRC-32.
pub(crate) fn entries(file: &[u8]) -> Result<BTreeMap<String, ZipEntry>, PthError> {
    let eocd = find_eocd(file)?;
    let (count, dir_size, dir_start) = directory(file, eocd)?;
    let dir_end = dir_start
        .checked_add(dir_size)
        .filter(|&end| end <= eocd)
        .ok_or_else(|| zip_err("central directory lies outside the file"))?;
    let mut out = BTreeMap::new();
    let mut at = dir_start;
    for _ in 0..count {
        if u32_at(file, at)? != CENTRAL_SIGNATURE {
            return Err(zip_err(format!("no central directory entry at byte {at}")));
        }
        let flags = u16_at(file, at + 8)?;
        let method = u16_at(file, at + 10)?;
        let crc = u32_at(file, at + 16)?;
        let compressed32 = u32_at(file, at + 20)?;
        let size32 = u32_at(file, at + 24)?;
        let name_len = usize::from(u16_at(file, at + 28)?);
        let extra_len = usize::from(u16_at(file, at + 30)?);
        let comment_len = usize::from(u16_at(file, at + 32)?);
        let local32 = u32_at(file, at + 42)?;
        let name_bytes = file
            .get(at + 46..at + 46 + name_len)
            .filter(|_| at + 46 + name_len <= dir_end)
            .ok_or_else(|| zip_err("central directory entry name is truncated"))?;
        let name = String::from_utf8_lossy(name_bytes).into_owned();
        let extra_start = at + 46 + name_len;
        let extra = file
            .get(extra_start..extra_start + extra_len)
            .ok_or_else(|| zip_err(format!("entry `{name}`: extra field is truncated")))?;
        let (mut size, mut compressed, mut local) =
            (to_usize(size32), to_usize(compressed32), to_usize(local32));
        zip64_fields(
            extra,
            &mut [
                (&mut size, size32 == SATURATED),
                (&mut compressed, compressed32 == SATURATED),
                (&mut local, local32 == SATURATED),
            ],
        )?;
        if flags & 1 != 0 {
            return Err(zip_err(format!("entry `{name}` is encrypted")));
        }
        if method != 0 {
            return Err(zip_err(format!(
                "entry `{name}` is compressed (method {method}); torch.save stores entries"
            )));
        }
        if compressed != size {
            return Err(zip_err(format!(
                "entry `{name}` is stored but its sizes differ"
            )));
        }
        let data = local_data(file, local, size, &name)?;
        out.insert(name.clone(), ZipEntry { data, crc });
        at += 46 + name_len + extra_len + comment_len;
    }
    Ok(out)
}

/// Checks entry `name`'s data against its CRC-32.
///
/// # Errors
/// [`PthError::Zip`] naming the entry when the data does not match.
pub(crate) fn verify(file: &[u8], name: &str, entry: &ZipEntry) -> Result<(), PthError> {
    let data = file
        .get(entry.data.clone())
        .ok_or_else(|| zip_err(format!("entry `{name}` runs past the end of the file")))?;
    let actual = crc32(data);
    if actual == entry.crc {
        Ok(())
    } else {
        Err(zip_err(format!(
            "entry `{name}` is corrupt: CRC-32 {actual:08x}, the directory says {:08x}",
            entry.crc
        )))
    }
}

/// The CRC-32 tables of the zip polynomial (reflected 0xEDB88320), for slicing by 8.
const CRC_TABLES: [[u32; 256]; 8] = crc_tables();

const fn crc_tables() -> [[u32; 256]; 8] {
    let mut t = [[0u32; 256]; 8];
    let mut i = 0;
    while i < 256 {
        let mut c = i as u32;
        let mut k = 0;
        while k < 8 {
            c = if c & 1 != 0 {
                0xEDB8_8320 ^ (c >> 1)
            } else {
                c >> 1
            };
            k += 1;
        }
        t[0][i] = c;
        i += 1;
    }
    let mut i = 0;
    while i < 256 {
        let mut s = 1;
        while s < 8 {
            let prev = t[s - 1][i];
            t[s][i] = (prev >> 8) ^ t[0][(prev & 0xff) as usize];
            s += 1;
        }
        i += 1;
    }
    t
}

/// The CRC-32 (ISO-HDLC) that zip entries and PNG chunks carry, of `data`, eight bytes per
/// step (about 1 s for the LARGE checkpoint). Public for tests that write such files.
pub fn crc32(data: &[u8]) -> u32 {
    let t = &CRC_TABLES;
    let mut c = !0u32;
    let mut chunks = data.chunks_exact(8);
    for b in &mut chunks {
        let lo = c ^ u32::from_le_bytes([b[0], b[1], b[2], b[3]]);
        c = t[7][(lo & 0xff) as usize]
            ^ t[6][((lo >> 8) & 0xff) as usize]
            ^ t[5][((lo >> 16) & 0xff) as usize]
            ^ t[4][(lo >> 24) as usize]
            ^ t[3][usize::from(b[4])]
            ^ t[2][usize::from(b[5])]
            ^ t[1][usize::from(b[6])]
            ^ t[0][usize::from(b[7])];
    }
    for &b in chunks.remainder() {
        c = (c >> 8) ^ t[0][((c ^ u32::from(b)) & 0xff) as usize];
    }
    !c
}

/// The end-of-central-directory record: the last 22 bytes, or earlier when a comment follows.
fn find_eocd(file: &[u8]) -> Result<usize, PthError> {
    let last = file
        .len()
        .checked_sub(EOCD_LEN)
        .ok_or_else(|| zip_err("file too short for a zip archive"))?;
    let first = last.saturating_sub(usize::from(u16::MAX));
    (first..=last)
        .rev()
        .find(|&at| u32_at(file, at).is_ok_and(|s| s == EOCD_SIGNATURE))
        .ok_or_else(|| zip_err("no end-of-central-directory record (truncated file?)"))
}

fn local_data(file: &[u8], at: usize, size: usize, name: &str) -> Result<Range<usize>, PthError> {
    if u32_at(file, at)? != LOCAL_SIGNATURE {
        return Err(zip_err(format!("entry `{name}` has no local header")));
    }
    let name_len = usize::from(u16_at(file, at + 26)?);
    let extra_len = usize::from(u16_at(file, at + 28)?);
    let start = at + 30 + name_len + extra_len;
    start
        .checked_add(size)
        .filter(|&end| end <= file.len())
        .map(|end| start..end)
        .ok_or_else(|| zip_err(format!("entry `{name}` runs past the end of the file")))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A one-entry stored archive `name` = `data`; with `zip64`, every size and offset field is
    /// saturated and the real values live in zip64 records.
    fn archive(name: &str, data: &[u8], zip64: bool, method: u16) -> Vec<u8> {
        let n = u16::try_from(name.len()).unwrap();
        let len = u32::try_from(data.len()).unwrap();
        let mut z = Vec::new();
        z.extend(LOCAL_SIGNATURE.to_le_bytes());
        z.extend([0; 22]);
        z.extend(n.to_le_bytes());
        z.extend(0u16.to_le_bytes());
        z.extend(name.as_bytes());
        z.extend(data);
        let dir = z.len();
        let (s32, o32) = if zip64 {
            (SATURATED, SATURATED)
        } else {
            (len, 0)
        };
        z.extend(CENTRAL_SIGNATURE.to_le_bytes());
        z.extend([0; 6]);
        z.extend(method.to_le_bytes());
        z.extend([0; 4]);
        z.extend(crc32(data).to_le_bytes());
        z.extend(s32.to_le_bytes());
        z.extend(s32.to_le_bytes());
        z.extend(n.to_le_bytes());
        z.extend((if zip64 { 28u16 } else { 0 }).to_le_bytes());
        z.extend([0; 10]);
        z.extend(o32.to_le_bytes());
        z.extend(name.as_bytes());
        if zip64 {
            z.extend(ZIP64_EXTRA_ID.to_le_bytes());
            z.extend(24u16.to_le_bytes());
            z.extend(u64::from(len).to_le_bytes());
            z.extend(u64::from(len).to_le_bytes());
            z.extend(0u64.to_le_bytes());
        }
        let dir_len = z.len() - dir;
        if zip64 {
            let record = z.len();
            z.extend(ZIP64_EOCD_SIGNATURE.to_le_bytes());
            z.extend([0; 28]);
            z.extend(1u64.to_le_bytes());
            z.extend((dir_len as u64).to_le_bytes());
            z.extend((dir as u64).to_le_bytes());
            z.extend(ZIP64_LOCATOR_SIGNATURE.to_le_bytes());
            z.extend([0; 4]);
            z.extend((record as u64).to_le_bytes());
            z.extend([0; 4]);
        }
        z.extend(EOCD_SIGNATURE.to_le_bytes());
        z.extend([0; 4]);
        if zip64 {
            z.extend([0xff; 12]);
        } else {
            z.extend([1, 0, 1, 0]);
            z.extend(u32::try_from(dir_len).unwrap().to_le_bytes());
            z.extend(u32::try_from(dir).unwrap().to_le_bytes());
        }
        z.extend([0; 2]);
        z
    }

    #[test]
    fn classic_and_zip64_directories_agree() {
        for zip64 in [false, true] {
            let z = archive("a/data.pkl", b"hello", zip64, 0);
            let e = entries(&z).unwrap();
            assert_eq!(&z[e["a/data.pkl"].data.clone()], b"hello", "zip64 {zip64}");
            verify(&z, "a/data.pkl", &e["a/data.pkl"]).unwrap();
        }
    }

    #[test]
    fn crc32_is_the_zip_checksum() {
        // The standard check value, and lengths around the 8-byte step.
        assert_eq!(crc32(b"123456789"), 0xCBF4_3926);
        assert_eq!(crc32(b""), 0);
        let data: Vec<u8> = (0..100u8).collect();
        for n in 0..data.len() {
            let bitwise = data[..n].iter().fold(!0u32, |mut c, &b| {
                c ^= u32::from(b);
                for _ in 0..8 {
                    c = if c & 1 != 0 {
                        0xEDB8_8320 ^ (c >> 1)
                    } else {
                        c >> 1
                    };
                }
                c
            });
            assert_eq!(crc32(&data[..n]), !bitwise, "length {n}");
        }
    }

    #[test]
    fn a_corrupt_entry_is_named_by_its_crc() {
        let mut z = archive("a/data/0", b"some tensor bytes", false, 0);
        let at = 30 + "a/data/0".len() + 3;
        z[at] ^= 0x10;
        let e = entries(&z).unwrap();
        let Err(PthError::Zip { problem }) = verify(&z, "a/data/0", &e["a/data/0"]) else {
            panic!("a flipped data byte was accepted");
        };
        assert!(
            problem.contains("a/data/0") && problem.contains("CRC-32"),
            "{problem}"
        );
    }

    #[test]
    fn malformed_archives_are_named() {
        let z = archive("x", b"abc", false, 8);
        let Err(PthError::Zip { problem }) = entries(&z) else {
            panic!("compressed entry accepted");
        };
        assert!(problem.contains("compressed"), "{problem}");
        let z = archive("x", b"abc", true, 0);
        for cut in 0..z.len() {
            assert!(entries(&z[..cut]).is_err(), "cut at {cut}");
        }
    }
}
