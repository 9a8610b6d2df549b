//! ftc-can against independent peers: python-can's `slcan` interface over TCP and over a
//! pty, cantools decoding and encoding with the same DBC, and python-can's candump log
//! reader on our log. Needs the Python peers (`scripts/setup`; `FTC_PYTHON` points at the
//! interpreter, default `.venv/bin/python`).

use ftc_can::candump::CandumpWriter;
use ftc_can::dbc::{Database, DecodeError};
use ftc_can::transport::{CanEndpoint, CanLink};
use ftc_can::CanFrame;
use serde_json::Value;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .unwrap()
        .to_path_buf()
}

fn python() -> PathBuf {
    std::env::var_os("FTC_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| root().join(".venv/bin/python"))
}

fn peer() -> PathBuf {
    root().join("scripts/peers/can_slcan_peer.py")
}

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("ftc-can-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Seeded in-range physical values for every signal of every message.
fn our_values(db: &Database) -> BTreeMap<String, Vec<f64>> {
    let mut x = 0x2545F491u64;
    let mut next = || {
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        (x >> 11) as f64 / (1u64 << 53) as f64
    };
    db.messages
        .iter()
        .map(|m| {
            let v = m
                .signals
                .iter()
                .map(|s| s.min + (s.max - s.min) * next())
                .collect();
            (m.name.clone(), v)
        })
        .collect()
}

async fn exchange(link_str: &str, channel: impl Fn(&CanLink) -> String, dbc: &str) {
    let db = Database::load(&root().join(dbc)).unwrap();
    let mut link = CanLink::open(&CanEndpoint::parse(link_str).unwrap(), 1_000_000)
        .await
        .unwrap();
    let dir = scratch(if link_str.contains("pty") {
        "peer-pty"
    } else {
        "peer-tcp"
    });
    let log_path = dir.join("ours.log");
    let mut log = CandumpWriter::create(&log_path, link.iface()).unwrap();
    let child = Command::new(python())
        .arg(peer())
        .args(["exchange", "--channel", &channel(&link), "--dbc"])
        .arg(root().join(dbc))
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("starting the python-can peer (run scripts/setup)");
    let waiter = tokio::task::spawn_blocking(move || child.wait_with_output().unwrap());

    // 1. What python-can sent, decoded by us.
    let mut decoded: BTreeMap<String, Vec<f64>> = BTreeMap::new();
    let mut raw: BTreeMap<String, Vec<u8>> = BTreeMap::new();
    let (mut unknown, mut rtr) = (0, 0);
    let mut t_us = 1_700_000_000_000_000u64;
    loop {
        let f = tokio::time::timeout(std::time::Duration::from_secs(20), link.recv())
            .await
            .expect("python-can peer sent nothing")
            .unwrap();
        t_us += 1000;
        log.write(t_us, &f).unwrap();
        if f.id().raw() == 0x7F0 {
            break;
        }
        let mut out = [0.0; 16];
        match db.decode(&f, &mut out) {
            Ok(i) => {
                let m = &db.messages[i];
                decoded.insert(m.name.clone(), out[..m.signals.len()].to_vec());
                raw.insert(m.name.clone(), f.payload().to_vec());
            }
            Err(DecodeError::UnknownId(_)) => unknown += 1,
            Err(DecodeError::WrongKind { what: "remote", .. }) => rtr += 1,
            Err(e) => panic!("unexpected decode error {e}"),
        }
    }
    assert_eq!(
        decoded.len(),
        db.messages.len(),
        "one frame of each message"
    );
    assert_eq!(
        (unknown, rtr),
        (1, 1),
        "the unknown id and the RTR were rejected"
    );
    assert_eq!(
        link.counters.rx_malformed, 1,
        "the malformed line was counted"
    );
    assert!(link.last_error.as_deref().unwrap().contains("t12"));

    // 2. Our frames, for cantools to decode.
    let ours = our_values(&db);
    let mut sent_frames: Vec<CanFrame> = Vec::new();
    for m in &db.messages {
        let f = m.encode(&ours[&m.name]).unwrap();
        assert!(link.send(&f).await.unwrap());
        t_us += 1000;
        log.write(t_us, &f).unwrap();
        sent_frames.push(f);
    }
    log.flush().unwrap();
    let out = waiter.await.unwrap();
    assert!(
        out.status.success(),
        "peer failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let j: Value = serde_json::from_slice(&out.stdout).unwrap();

    for m in &db.messages {
        // python → us: cantools' decode of the same bytes equals ours exactly
        assert_eq!(
            hex(&raw[&m.name]),
            j["sent_raw"][&m.name].as_str().unwrap(),
            "{}",
            m.name
        );
        for (k, s) in m.signals.iter().enumerate() {
            let theirs = j["sent"][&m.name][&s.name].as_f64().unwrap();
            let us = decoded[&m.name][k];
            assert!(
                (theirs - us).abs() <= 1e-12 * theirs.abs().max(1.0),
                "{}.{}: cantools {theirs} vs ours {us}",
                m.name,
                s.name
            );
        }
        // us → python: cantools decodes our frame to our value within half a step
        let f = sent_frames.iter().find(|f| f.id() == m.id).unwrap();
        assert_eq!(
            hex(f.payload()),
            j["received_raw"][&m.name].as_str().unwrap()
        );
        let mut back = [0.0; 16];
        m.decode(f, &mut back).unwrap();
        for (k, s) in m.signals.iter().enumerate() {
            let theirs = j["received"][&m.name][&s.name].as_f64().unwrap();
            let want = ours[&m.name][k];
            assert!(
                (theirs - want).abs() <= s.factor.abs() * 0.5 + 1e-9,
                "{}.{}: sent {want}, cantools decoded {theirs}",
                m.name,
                s.name
            );
            assert!((theirs - back[k]).abs() <= 1e-12 * theirs.abs().max(1.0));
        }
    }

    // 3. python-can reads our candump log back frame for frame.
    drop(log);
    let out = Command::new(python())
        .arg(peer())
        .args(["logcheck", "--log"])
        .arg(&log_path)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let frames: Vec<Value> = serde_json::from_slice(&out.stdout).unwrap();
    let text = std::fs::read_to_string(&log_path).unwrap();
    assert_eq!(frames.len(), text.lines().count());
    for (line, fr) in text.lines().zip(&frames) {
        let ours = ftc_can::candump::parse_line(line).unwrap();
        assert_eq!(
            fr["id"].as_u64().unwrap() as u32,
            ours.frame.id().raw(),
            "{line}"
        );
        assert_eq!(
            fr["rtr"].as_bool().unwrap(),
            ours.frame.kind() == ftc_can::FrameKind::Remote
        );
        assert_eq!(
            fr["data"].as_str().unwrap(),
            hex(ours.frame.payload()),
            "{line}"
        );
        assert!((fr["t"].as_f64().unwrap() - ours.time_s).abs() < 1e-6);
    }
}

fn hex(b: &[u8]) -> String {
    b.iter().map(|x| format!("{x:02x}")).collect()
}

#[tokio::test(flavor = "current_thread")]
async fn slcan_tcp_with_python_can_and_cantools_wind_turbine() {
    exchange(
        "slcan:tcpin:127.0.0.1:0",
        |l| format!("socket://{}", l.local_addr().unwrap()),
        "config/can/wind-turbine.dbc",
    )
    .await;
}

#[tokio::test(flavor = "current_thread")]
async fn slcan_pty_with_python_can_and_cantools_helicopter() {
    let link = scratch("pty").join("slcan-pty");
    let s = format!("slcan:pty:{}", link.display());
    exchange(
        &s,
        |_| link.display().to_string(),
        "config/can/helicopter.dbc",
    )
    .await;
}
