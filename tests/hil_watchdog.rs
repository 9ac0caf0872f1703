//! Hardware-in-the-loop: the virtual board over a real pseudo-terminal, driven by a raw
//! client written only from `firmware-proto/README.md`: when the host stops heartbeating,
//! the board vents within the specified watchdog time.

mod support;

use softworm_firmware_proto as fp;
use std::io::Read;
use std::time::{Duration, Instant};
use support::Rig;

fn send(port: &mut dyn serialport::SerialPort, m: &fp::Message) {
    let mut buf = [0u8; 64];
    let n = fp::encode_serial(m, &mut buf).unwrap();
    port.write_all(&buf[..n]).unwrap();
}

#[test]
fn the_rig_vents_within_the_watchdog_time_when_heartbeats_stop() {
    let rig = Rig::start(&["--transport", "serial"]);
    let mut port = serialport::new(rig.device.to_string_lossy(), 1_000_000)
        .timeout(Duration::from_millis(5))
        .open()
        .unwrap();
    let mut dec = fp::SerialDecoder::new();
    let mut seq = 0u16;
    let mut next = || {
        seq = seq.wrapping_add(1);
        seq
    };
    send(
        &mut *port,
        &fp::Message::Configure(fp::Configure {
            seq: next(),
            channel: 0,
            mode: fp::ChannelMode::Regulator,
            max_pressure: fp::Pressure::from_pa(150_000),
            sample_rate_hz: 200,
        }),
    );
    send(
        &mut *port,
        &fp::Message::SetPressure(fp::SetPressure {
            seq: next(),
            channel: 0,
            setpoint: fp::Pressure::from_pa(80_000),
        }),
    );
    // Heartbeat for 2 s while the channel fills.
    let t0 = Instant::now();
    let mut last_hb = Instant::now() - Duration::from_secs(1);
    let mut peak = 0.0f64;
    let mut buf = [0u8; 512];
    let mut acks_ok = 0;
    while t0.elapsed() < Duration::from_secs(2) {
        if last_hb.elapsed() >= Duration::from_millis(fp::HEARTBEAT_PERIOD_MS as u64) {
            send(
                &mut *port,
                &fp::Message::Heartbeat(fp::Heartbeat {
                    seq: next(),
                    counter: 0,
                }),
            );
            last_hb = Instant::now();
        }
        if let Ok(n) = port.read(&mut buf) {
            for m in dec.feed(&buf[..n]).flatten() {
                match m {
                    fp::Message::Sample(s) => {
                        peak = peak.max(s.pressures[0].to_pa_f64().unwrap_or(0.0))
                    }
                    fp::Message::Ack(a) if a.status == fp::AckStatus::OK => acks_ok += 1,
                    _ => {}
                }
            }
        }
    }
    assert!(
        acks_ok >= 3,
        "configure, set-point and heartbeats are acknowledged ({acks_ok})"
    );
    assert!(peak > 40e3, "channel 0 rose under the set-point: {peak} Pa");
    // Stop heartbeating; watch for the watchdog Status and the pressure falling.
    let silent_since = last_hb;
    let mut tripped_after = None;
    let mut low_after = None;
    while silent_since.elapsed() < Duration::from_secs(3)
        && (tripped_after.is_none() || low_after.is_none())
    {
        if let Ok(n) = port.read(&mut buf) {
            for m in dec.feed(&buf[..n]).flatten() {
                match m {
                    fp::Message::Status(s)
                        if s.flags.contains(fp::StatusFlags::WATCHDOG_TRIPPED)
                            && tripped_after.is_none() =>
                    {
                        assert_eq!(s.vented_mask & 0x0F, 0x0F, "all channels vented");
                        tripped_after = Some(silent_since.elapsed());
                    }
                    fp::Message::Sample(s)
                        if tripped_after.is_some()
                            && low_after.is_none()
                            && s.pressures[0].to_pa_f64().unwrap_or(f64::MAX) < 5e3 =>
                    {
                        low_after = Some(silent_since.elapsed());
                    }
                    _ => {}
                }
            }
        }
    }
    let tripped = tripped_after.expect("the board must report the watchdog trip");
    eprintln!(
        "watchdog: vented {:.0} ms after the last heartbeat; channel 0 below 5 kPa after {:?}",
        tripped.as_secs_f64() * 1e3,
        low_after
    );
    // 300 ms by the specification. The exact trip time is asserted with injected time in
    // softworm-rig's board tests; over a real pty on a busy CI machine only the order is
    // certain (never early), so the late bound here is wide: it catches a watchdog that never
    // fires or fires on the wrong clock, not scheduling jitter.
    assert!(
        tripped >= Duration::from_millis(fp::WATCHDOG_TIMEOUT_MS as u64 - 20),
        "tripped too early: {tripped:?}"
    );
    assert!(
        tripped <= Duration::from_millis(3 * fp::WATCHDOG_TIMEOUT_MS as u64),
        "tripped late: {tripped:?}"
    );
    assert!(
        low_after.is_some(),
        "the channel must actually empty after the trip"
    );
    // Set-points are refused until the fault is cleared.
    send(
        &mut *port,
        &fp::Message::SetPressure(fp::SetPressure {
            seq: 900,
            channel: 0,
            setpoint: fp::Pressure::from_pa(50_000),
        }),
    );
    let t = Instant::now();
    let mut refused = false;
    while t.elapsed() < Duration::from_millis(500) && !refused {
        if let Ok(n) = port.read(&mut buf) {
            refused |= dec.feed(&buf[..n]).flatten().any(|m| matches!(m, fp::Message::Ack(a) if a.seq == 900 && a.status != fp::AckStatus::OK));
        }
    }
    assert!(refused, "a tripped board refuses set-points");
    drop(rig);
}
