//! The binary formats' readers and writers, in MB/s of the file they read or write.
//! `cargo bench --bench formats`. In memory (no disk in the figure): what the format costs,
//! not what the disk does. The whole export of an hour of a 1 kHz record, from disk with its
//! peak memory, is `tools/export-bench`.
//!
//! - `blf_write_100k` / `blf_read_100k`: 100 000 classic 8-byte frames through the BLF
//!   writer (zlib at its default level) and the streaming reader; MB/s of the object stream
//!   (48 bytes a frame), not of the smaller deflated file.
//! - `rpc3_write_{float,int16}` / `rpc3_read_{float,int16}`: 36 channels × 100 000 samples.
//! - `mf4_write_loop`: 100 000 records of a loop group of 53 float64 channels.

use std::hint::black_box;
use std::io::Cursor;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use leafhil_formats::{blf, mf4, rpc3};

const FRAMES: u64 = 100_000;
const SAMPLES: u64 = 100_000;
const CHANNELS: usize = 36;

fn blf_file() -> Vec<u8> {
    let mut w = blf::Writer::new(Cursor::new(Vec::new()), 1_797_285_806_000).unwrap();
    for i in 0..FRAMES {
        let d = u32::try_from(i)
            .unwrap()
            .wrapping_mul(2_654_435_761)
            .to_le_bytes();
        let m = blf::CanMessage::new(
            i * 500_000,
            1,
            (0x100 + (i % 4) as u32, false),
            false,
            &[d[0], d[1], d[2], d[3], 0, 0, 0, i.to_le_bytes()[0]],
        )
        .unwrap();
        w.push(&m).unwrap();
    }
    w.finish().unwrap().0.into_inner()
}

fn rpc3_spec(dt: rpc3::DataType) -> rpc3::Spec {
    rpc3::Spec {
        delta_t: 0.001,
        data_type: dt,
        time_type: "RESPONSE",
        channels: (0..CHANNELS)
            .map(|c| rpc3::Channel {
                name: format!("out:ch{c}"),
                unit: "N".into(),
                scale: rpc3::int16_scale(1000.0),
                limits: (-1000.0, 1000.0),
            })
            .collect(),
        samples: SAMPLES,
        extra: Vec::new(),
    }
}

fn rpc3_file(dt: rpc3::DataType) -> Vec<u8> {
    let mut w = rpc3::Writer::new(Vec::new(), rpc3_spec(dt)).unwrap();
    let mut row = vec![0.0; CHANNELS];
    for k in 0..SAMPLES {
        for (c, v) in row.iter_mut().enumerate() {
            *v = 1000.0 * ((k as f64) * 1e-3 * (c + 1) as f64).sin();
        }
        w.push(&row).unwrap();
    }
    w.finish().unwrap()
}

fn bench(c: &mut Criterion) {
    let file = blf_file();
    let mut g = c.benchmark_group("formats");
    g.sample_size(10);
    // BLF by its inflated object stream (48 bytes a classic frame): what the writer deflates
    // and the reader inflates and parses; the file itself is some 4× smaller.
    g.throughput(Throughput::Bytes(FRAMES * 48));
    g.bench_function("blf_write_100k", |b| b.iter(|| black_box(blf_file().len())));
    g.bench_function("blf_read_100k", |b| {
        b.iter(|| {
            let r = blf::Reader::new(Cursor::new(&file)).unwrap();
            black_box(r.map(Result::unwrap).count())
        })
    });
    for (name, dt) in [
        ("float", rpc3::DataType::Float32),
        ("int16", rpc3::DataType::Int16),
    ] {
        let file = rpc3_file(dt);
        g.throughput(Throughput::Bytes(file.len() as u64));
        g.bench_function(format!("rpc3_write_{name}"), |b| {
            b.iter(|| black_box(rpc3_file(dt).len()))
        });
        g.bench_function(format!("rpc3_read_{name}"), |b| {
            b.iter(|| {
                let mut c = Cursor::new(&file);
                let h = rpc3::read_header(&mut c).unwrap();
                let all: Vec<usize> = (0..CHANNELS).collect();
                let mut sum = 0.0;
                rpc3::read_data(&mut c, &h, &all, |_, v| sum += v[0]).unwrap();
                black_box(sum)
            })
        });
    }
    let n = 53;
    let group = || mf4::Group {
        name: "loop".into(),
        comment: String::new(),
        master: "t".into(),
        channels: (0..n)
            .map(|i| mf4::Channel::new(&format!("out:ch{i}"), "N", "", mf4::Kind::F64))
            .collect(),
        bus: None,
    };
    let write = || {
        let mut w = mf4::Writer::new(Cursor::new(Vec::new()), 0, "bench").unwrap();
        w.begin(group()).unwrap();
        let mut rec = vec![0u8; group().record_bytes() as usize];
        for k in 0..SAMPLES {
            rec[..8].copy_from_slice(&(k as f64 * 1e-3).to_le_bytes());
            rec[8..16].copy_from_slice(&(k as f64).to_le_bytes());
            w.record(&rec).unwrap();
        }
        w.end().unwrap();
        w.finish().unwrap().into_inner().len()
    };
    g.throughput(Throughput::Bytes(write() as u64));
    g.bench_function("mf4_write_loop", |b| b.iter(|| black_box(write())));
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
