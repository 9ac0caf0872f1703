//! Helpers shared by the plant's integration tests.
#![allow(dead_code)]

use softworm_hal::{Command, MAX_CHANNELS, PressureRig};
use softworm_plant::{Plant, PlantConfig};

/// Rear anchor, extender, front anchor, twister.
pub const REAR: usize = 0;
pub const EXTENDER: usize = 1;
pub const FRONT: usize = 2;
pub const TWISTER: usize = 3;

/// A command with the given set-points (Pa) on the listed channels; every other channel
/// vented.
pub fn command(setpoints: &[(usize, f64)]) -> Command {
    let mut c = Command {
        setpoint_pa: [0.0; MAX_CHANNELS],
        vent_mask: u8::MAX,
    };
    for &(ch, p) in setpoints {
        c.setpoint_pa[ch] = p;
        c.vent_mask &= !(1 << ch);
    }
    c
}

pub fn plant(cfg: PlantConfig) -> Plant {
    Plant::new(cfg).expect("configuration builds")
}

/// Sends `cmd` and advances `secs` in 1 ms steps.
pub fn hold(p: &mut Plant, setpoints: &[(usize, f64)], secs: f64) {
    p.send(&command(setpoints)).unwrap();
    run(p, secs);
}

/// Advances `secs` in 1 ms steps.
pub fn run(p: &mut Plant, secs: f64) {
    let n = (secs / 1e-3).round() as usize;
    for _ in 0..n {
        p.advance(1e-3);
    }
}

/// Advances `secs` in 1 ms steps, calling `f` after each.
pub fn run_with(p: &mut Plant, secs: f64, mut f: impl FnMut(&mut Plant)) {
    let n = (secs / 1e-3).round() as usize;
    for _ in 0..n {
        p.advance(1e-3);
        f(p);
    }
}
