//! The virtual board: a simulated valve board that speaks the softworm board protocol, so that
//! the host side (controller, HIL tests, `wormctl`) can be exercised without hardware.
//!
//! **Owns**: the board side of `firmware-proto/README.md` section 6, protocol 1.1
//! ([`VirtualBoard`]: Acks and their status codes, Configure, set-points, valves, vents, Status
//! and Version, capabilities with its limits, Reset, the checked CAN form and its mode, samples
//! at the configured rate, the watchdog, the over-pressure rule and the 1.1 clearing rule; and,
//! with [`BoardConfig::protocol_1_0`], a 1.0 board for testing hosts against), its mapping onto a
//! [`softworm_plant::Plant`] through [`softworm_hal::Command`], and fault injection
//! ([`RigFaults`], [`FaultInjector`]).
//!
//! **Must not touch**: I/O, clocks, threads, the wire encodings (those are
//! `softworm-firmware-proto`'s and `softworm-slcan`'s) and the plant's physics. Time is an
//! argument (`now_s`, board seconds since reset); the same calls give the same outputs bit for
//! bit. The serving loop (`wormctl rig`) owns the pty, the clock and the byte-level faults.
//!
//! ```
//! use softworm_firmware_proto::{Configure, ChannelMode, Heartbeat, Message, Pressure, SetPressure};
//! use softworm_rig::{BoardConfig, RigFaults, VirtualBoard};
//!
//! let mut board = VirtualBoard::paper_worm(BoardConfig::default(), &RigFaults::default())?;
//! let _status_after_reset = board.tick(0.0);
//! let cfg = Message::Configure(Configure {
//!     seq: 1, channel: 0, mode: ChannelMode::Regulator,
//!     max_pressure: Pressure::from_pa(150_000), sample_rate_hz: 100,
//! });
//! let out = board.handle(0.001, &cfg);
//! assert!(out.iter().any(|m| matches!(m, Message::Ack(a) if a.seq == 1 && a.status.is_ok())));
//! let sp = Message::SetPressure(SetPressure { seq: 2, channel: 0, setpoint: Pressure::from_pa(100_000) });
//! board.handle(0.002, &sp);
//! let samples = board.tick(0.5).iter().filter(|m| matches!(m, Message::Sample(_))).count();
//! assert!(samples >= 49);
//! # Ok::<(), softworm_plant::PlantError>(())
//! ```
#![forbid(unsafe_code)]

mod board;
mod faults;

pub use board::{BOARD_SENSOR_RATE_HZ, BoardConfig, MAX_SAMPLE_CATCH_UP, VirtualBoard};
pub use faults::{FaultInjector, RigFaults};
