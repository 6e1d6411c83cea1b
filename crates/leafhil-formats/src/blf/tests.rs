//! The reader against the writer, cut containers, bad files and dates.
#![allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]

use super::*;
use std::io::{Cursor, Read};

use super::layout::{le32, systemtime_of_unix_ms, unix_ms_of_systemtime};

fn msgs(n: u64) -> Vec<CanMessage> {
    (0..n)
        .map(|i| {
            let fd = i % 3 == 0;
            let len = if fd { 64 } else { (i % 9) as usize };
            let data: Vec<u8> = (0..len).map(|j| (i as u8).wrapping_add(j as u8)).collect();
            CanMessage::new(
                i * 1_000_000 + 7,
                1,
                (0x100 + (i as u32 % 5), i % 7 == 0),
                fd,
                &data,
            )
            .unwrap()
        })
        .collect()
}

fn write(ms: &[CanMessage]) -> Vec<u8> {
    let mut w = Writer::new(Cursor::new(Vec::new()), 1_797_285_806_500).unwrap();
    for m in ms {
        w.push(m).unwrap();
    }
    w.finish().unwrap().0.into_inner()
}

#[test]
fn what_is_written_reads_back_across_containers() {
    // 5000 messages: several 128 KiB containers.
    let ms = msgs(5000);
    let bytes = write(&ms);
    let r = Reader::new(Cursor::new(&bytes)).unwrap();
    assert_eq!(r.header.start_unix_ms, Some(1_797_285_806_500));
    assert_eq!(r.header.file_size, bytes.len() as u64);
    assert_eq!(r.header.object_count, 5000);
    let back: Vec<Object> = r.map(Result::unwrap).collect();
    assert_eq!(back, ms.iter().map(|m| Object::Can(*m)).collect::<Vec<_>>());
}

#[test]
fn an_object_cut_across_two_containers_is_joined() {
    // Two uncompressed containers, the second object split between them.
    let ms = msgs(2);
    let one = write(&ms);
    let inner = inflate_all(&one);
    let cut = 48 + 20;
    let mut f = one[..FILE_HEADER_SIZE as usize].to_vec();
    for part in [&inner[..cut], &inner[cut..]] {
        let size = (32 + part.len()) as u32;
        f.extend_from_slice(b"LOBJ");
        f.extend_from_slice(&16u16.to_le_bytes());
        f.extend_from_slice(&1u16.to_le_bytes());
        f.extend_from_slice(&size.to_le_bytes());
        f.extend_from_slice(&LOG_CONTAINER.to_le_bytes());
        f.extend_from_slice(&0u16.to_le_bytes());
        f.extend_from_slice(&[0u8; 6]);
        f.extend_from_slice(&(part.len() as u32).to_le_bytes());
        f.extend_from_slice(&[0u8; 4]);
        f.extend_from_slice(part);
        f.extend_from_slice(&[0u8; 4][..size as usize % 4]);
    }
    let back: Vec<Object> = Reader::new(Cursor::new(&f))
        .unwrap()
        .map(Result::unwrap)
        .collect();
    assert_eq!(back, ms.iter().map(|m| Object::Can(*m)).collect::<Vec<_>>());
}

fn inflate_all(file: &[u8]) -> Vec<u8> {
    let mut out = Vec::new();
    let mut at = FILE_HEADER_SIZE as usize;
    while at + 32 <= file.len() {
        let size = le32(file, at + 8) as usize;
        let mut z = flate2::read::ZlibDecoder::new(&file[at + 32..at + size]);
        z.read_to_end(&mut out).unwrap();
        at += size + size % 4;
    }
    out
}

fn err_of(bytes: &[u8]) -> String {
    match Reader::new(Cursor::new(bytes)) {
        Err(e) => e.to_string(),
        Ok(r) => {
            let e = r.filter_map(Result::err).next();
            e.map(|e| e.to_string())
                .unwrap_or_else(|| "no error".into())
        }
    }
}

#[test]
fn bad_files_say_where() {
    let good = write(&msgs(50));
    assert_eq!(err_of(&good), "no error");
    let mut magic = good.clone();
    magic[0] = b'X';
    assert!(
        err_of(&magic).starts_with("byte 0: not a BLF file"),
        "{}",
        err_of(&magic)
    );
    assert!(err_of(&good[..40]).contains("truncated"));
    let cut = &good[..good.len() - 10];
    let e = err_of(cut);
    assert!(
        e.contains("truncated: the file ends") && e.contains("into the object at byte 144 of"),
        "{e}"
    );
    // A container whose deflated data is garbage.
    let mut z = good.clone();
    for b in &mut z[180..200] {
        *b ^= 0x5A;
    }
    let e = err_of(&z);
    assert!(
        e.contains("does not inflate") || e.contains("inflates to"),
        "{e}"
    );
    // A container that lies about its uncompressed size.
    let mut lie = good.clone();
    lie[144 + 24] ^= 1;
    let e = err_of(&lie);
    assert!(e.starts_with("byte 168: the container says"), "{e}");
    // An object size past the bound.
    let mut big = good.clone();
    big[144 + 8..144 + 12].copy_from_slice(&u32::MAX.to_le_bytes());
    assert!(
        err_of(&big).starts_with("byte 152: object size"),
        "{}",
        err_of(&big)
    );
}

#[test]
fn systemtime_round_trips() {
    let ms = 1_797_285_806_500;
    let st = systemtime_of_unix_ms(ms);
    assert_eq!(st, [2026, 12, 1, 14, 22, 3, 26, 500]);
    assert_eq!(unix_ms_of_systemtime(&st), Some(ms));
    assert_eq!(unix_ms_of_systemtime(&[0; 8]), None);
}

#[test]
fn lengths_and_ids_are_checked_on_write() {
    assert!(CanMessage::new(0, 1, (0x800, false), false, &[]).is_err());
    assert!(CanMessage::new(0, 1, (0x2000_0000, true), false, &[]).is_err());
    assert!(CanMessage::new(0, 1, (1, false), false, &[0; 9]).is_err());
    assert!(CanMessage::new(0, 1, (1, false), true, &[0; 13]).is_err());
    assert!(CanMessage::new(0, 1, (1, false), true, &[0; 12]).is_ok());
}
