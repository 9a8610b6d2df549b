//! Per-frame cost of the CAN codecs: DBC encode and decode of the wind turbine's
//! measurement frames (through the signal map, as the emulator and gateway do), and the
//! SLCAN line encoder and decoder. Results and targets: docs/bench-can.md.

use criterion::{criterion_group, criterion_main, Criterion};
use ftc_can::signal_map::CanSignalMap;
use ftc_can::slcan::{encode_frame, SlcanDecoder};
use std::hint::black_box;
use std::path::Path;

fn map() -> CanSignalMap {
    CanSignalMap::load(
        &Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/can/wind-turbine.toml"),
    )
    .unwrap()
}

fn codecs(c: &mut Criterion) {
    let m = map();
    let y = [0.05, 0.06, 0.3, 1.6755, 162.0, 29_600.0, 4.8e6, 14.2];
    let mut frames = Vec::new();
    m.encode(&m.measurement, &y, |f| frames.push(f)).unwrap();
    let n = frames.len() as u64;
    let mut g = c.benchmark_group("dbc");
    g.throughput(criterion::Throughput::Elements(n));
    g.bench_function(
        "encode wind-turbine measurement (3 frames, 8 signals)",
        |b| {
            b.iter(|| {
                m.encode(&m.measurement, black_box(&y), |f| {
                    black_box(f);
                })
                .unwrap()
            })
        },
    );
    let mut out = [0.0; 8];
    g.bench_function(
        "decode wind-turbine measurement (3 frames, 8 signals)",
        |b| {
            b.iter(|| {
                for f in &frames {
                    black_box(m.decode(&m.measurement, black_box(f), &mut out).unwrap());
                }
            })
        },
    );
    g.finish();
    let mut g = c.benchmark_group("slcan");
    g.throughput(criterion::Throughput::Elements(n));
    let mut buf = Vec::with_capacity(256);
    g.bench_function("encode 3 frames", |b| {
        b.iter(|| {
            buf.clear();
            for f in &frames {
                encode_frame(black_box(f), &mut buf).unwrap();
            }
            black_box(buf.len())
        })
    });
    let mut line = Vec::new();
    for f in &frames {
        encode_frame(f, &mut line).unwrap();
    }
    let mut dec = SlcanDecoder::new();
    g.bench_function("decode 3 frames", |b| {
        b.iter(|| {
            let mut k = 0;
            for &byte in black_box(&line) {
                if let Some(Ok(_)) = dec.push(byte) {
                    k += 1;
                }
            }
            assert_eq!(k, 3);
        })
    });
    g.finish();
}

criterion_group!(benches, codecs);
criterion_main!(benches);
