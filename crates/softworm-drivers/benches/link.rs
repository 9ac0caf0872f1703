//! Link benchmarks over a real pty pair against a minimal board responder thread:
//! set-point-to-Ack latency (p50, p99 over 2000 round trips) for serial and SLCAN, and the
//! sample throughput the host decodes. Run with `cargo bench -p softworm-drivers --bench link`.

use serialport::{SerialPort, TTYPort};
use softworm_drivers::slcan::{self, Line};
use softworm_drivers::{LatencyHistogram, Link, SerialTransport, SlcanTransport, Transport, recv};
use softworm_firmware_proto::{
    Ack, AckStatus, CanDecoded, Message, NodeId, Pressure, SERIAL_FRAME_CAPACITY, Sample,
    SampleFlags, SerialDecoder, SetPressure, SetPressures, decode_can, encode_can, encode_serial,
};
use std::io::{Read, Write};
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

const ROUND_TRIPS: usize = 2000;
const SAMPLES: u32 = 50_000;

#[derive(Clone, Copy)]
enum Wire {
    Serial,
    Slcan(NodeId),
}

fn encode(m: &Message, wire: Wire, out: &mut Vec<u8>) {
    match wire {
        Wire::Serial => {
            let mut f = [0u8; SERIAL_FRAME_CAPACITY];
            let n = encode_serial(m, &mut f).unwrap();
            out.extend_from_slice(&f[..n]);
        }
        Wire::Slcan(node) => {
            for f in encode_can(m, node).unwrap().as_slice() {
                slcan::encode_frame(f, out);
            }
        }
    }
}

fn sample(seq: u16) -> Message {
    Message::Sample(Sample {
        seq,
        board_time_us: u32::from(seq) * 1000,
        pressures: [Pressure::from_pa(1230); 4],
        supply: Pressure::from_pa(200_000),
        flags: SampleFlags(0),
    })
}

/// Acks every host message at once; on `GetStatus` blasts `SAMPLES` samples.
fn responder(mut master: TTYPort, wire: Wire, stop: Arc<AtomicBool>) {
    master.set_timeout(Duration::from_millis(5)).unwrap();
    let mut dec = SerialDecoder::new();
    let mut lines = slcan::LineDecoder::new();
    let mut buf = [0u8; 4096];
    let mut out = Vec::new();
    while !stop.load(Ordering::Relaxed) {
        let n = match master.read(&mut buf) {
            Ok(n) => n,
            Err(_) => continue,
        };
        let mut msgs = Vec::new();
        match wire {
            Wire::Serial => msgs.extend(dec.feed(&buf[..n]).flatten()),
            Wire::Slcan(_) => {
                for l in lines.feed(&buf[..n]) {
                    if let Ok(Line::Frame(f)) = l
                        && let Some(f) = f.to_proto()
                        && let Ok((_, CanDecoded::Message(m))) = decode_can(&f)
                    {
                        msgs.push(m);
                    }
                }
            }
        }
        out.clear();
        for m in msgs {
            let ack = Message::Ack(Ack {
                seq: m.seq(),
                acked_type: m.msg_type().code(),
                status: AckStatus::OK,
            });
            encode(&ack, wire, &mut out);
            if matches!(m, Message::GetStatus(_)) {
                let _ = master.write_all(&out);
                out.clear();
                for s in 0..SAMPLES {
                    encode(&sample(s as u16), wire, &mut out);
                    if out.len() > 16 * 1024 {
                        let _ = master.write_all(&out);
                        out.clear();
                    }
                }
            }
        }
        if !out.is_empty() {
            let _ = master.write_all(&out);
        }
    }
}

async fn bench(name: &str, wire: Wire, open: impl Fn(PathBuf) -> Box<dyn Transport>) {
    let (master, slave) = TTYPort::pair().expect("pty pair");
    let path = PathBuf::from(slave.name().unwrap());
    drop(slave);
    let stop = Arc::new(AtomicBool::new(false));
    let th = {
        let stop = stop.clone();
        std::thread::spawn(move || responder(master, wire, stop))
    };
    let transport = open(path);
    let mut link: Box<dyn Link> = tokio::task::spawn_blocking(move || transport.open())
        .await
        .unwrap()
        .expect("open link");
    let serial = matches!(wire, Wire::Serial);
    let mut hist = LatencyHistogram::new();
    for i in 0..ROUND_TRIPS + 100 {
        let seq = i as u16;
        let p = Pressure::from_pa((i % 1000) as i32 * 100);
        let msg = if serial {
            Message::SetPressures(SetPressures {
                seq,
                setpoints: [p, Pressure::NONE, p, Pressure::NONE],
            })
        } else {
            Message::SetPressure(SetPressure {
                seq,
                channel: 0,
                setpoint: p,
            })
        };
        let t0 = Instant::now();
        link.send(&msg).unwrap();
        loop {
            match tokio::time::timeout(Duration::from_secs(2), recv(&mut *link)).await {
                Ok(Ok(Message::Ack(a))) if a.seq == seq => break,
                Ok(Ok(_)) => {}
                Ok(Err(e)) => panic!("link failed: {e}"),
                Err(_) => panic!("no Ack in 2 s"),
            }
        }
        if i >= 100 {
            hist.record(t0.elapsed()); // the first 100 are warm-up
        }
    }
    let s = hist.summary();
    println!(
        "{name:7} set-point -> Ack over pty: n = {}, p50 = {:?}, p99 = {:?}, max = {:?}",
        s.count,
        s.p50.unwrap(),
        s.p99.unwrap(),
        s.max.unwrap()
    );

    link.send(&Message::GetStatus(softworm_firmware_proto::GetStatus {
        seq: 60_000,
    }))
    .unwrap();
    let mut got = 0u32;
    let mut t0 = None;
    while got < SAMPLES {
        match tokio::time::timeout(Duration::from_secs(5), recv(&mut *link)).await {
            Ok(Ok(Message::Sample(_))) => {
                t0.get_or_insert_with(Instant::now);
                got += 1;
            }
            Ok(Ok(_)) => {}
            Ok(Err(e)) => panic!("link failed: {e}"),
            Err(_) => break,
        }
    }
    let dt = t0.map_or(0.0, |t| t.elapsed().as_secs_f64());
    let st = link.stats();
    println!(
        "{name:7} sample throughput: {got} samples in {dt:.3} s = {:.0} samples/s (4 channels each: {:.0} channel readings/s); decode errors {}",
        f64::from(got) / dt,
        4.0 * f64::from(got) / dt,
        st.decode_errors()
    );
    drop(link);
    stop.store(true, Ordering::Relaxed);
    let _ = th.join();
}

fn main() {
    // `cargo test --benches` runs this binary too: keep that quick.
    if std::env::args().any(|a| a == "--test") || std::env::args().all(|a| a != "--bench") {
        println!("link bench: run with `cargo bench -p softworm-drivers --bench link`");
        return;
    }
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap();
    rt.block_on(async {
        bench("serial", Wire::Serial, |p| {
            Box::new(SerialTransport::new(p))
        })
        .await;
        let node = NodeId::new(3).unwrap();
        bench("slcan", Wire::Slcan(node), move |p| {
            Box::new(SlcanTransport::new(p, node))
        })
        .await;
    });
}
