//! Plain subcommands against a running `wormd` over iceoryx2 (`softworm-ipc`): `status`,
//! `vent`, `stop`, `crawl`, `insert`, `set-pressure`. For scripts and hardware-in-the-loop
//! rigs: exit 0 when the daemon accepted, 3 with its reason when it refused, 4 when no daemon
//! answers, 2 for bad arguments.

use crate::error::{bad_input, daemon_absent, run_failed};
use anyhow::Result;
use clap::Args;
use softworm_ipc::{Client, Command, CommandKind, IpcError, SafetyCommand, WormState, flags};
use std::time::Duration;

/// How long a command waits for the daemon's answer.
pub const REPLY_TIMEOUT: Duration = Duration::from_secs(2);

/// Where the daemon is.
#[derive(Debug, Args, Clone)]
pub struct Target {
    /// The daemon's iceoryx2 service prefix (`[ipc] service_prefix` in wormd.toml).
    #[arg(long, default_value = "softworm")]
    pub prefix: String,
}

/// `wormctl status`.
#[derive(Debug, Args)]
pub struct StatusArgs {
    /// One JSON object instead of the table.
    #[arg(long)]
    json: bool,
    #[command(flatten)]
    target: Target,
}

/// `wormctl crawl`.
#[derive(Debug, Args)]
pub struct CrawlArgs {
    /// Distance to crawl (mm); 0 = until the end plate (or --cycles).
    #[arg(long)]
    distance_mm: f64,
    /// Crawl cycles at most (0 = no limit).
    #[arg(long, default_value_t = 0)]
    cycles: u32,
    /// Wait until the goal ends and report it (exit 3 if it faulted).
    #[arg(long)]
    wait: bool,
    #[command(flatten)]
    target: Target,
}

/// `wormctl insert`.
#[derive(Debug, Args)]
pub struct InsertArgs {
    /// Believed angle of the holes relative to the prongs (deg; default: the robot's).
    #[arg(long)]
    hole_angle_deg: Option<f64>,
    /// The true angle lies within this of the belief (deg; default: the robot's).
    #[arg(long)]
    tolerance_deg: Option<f64>,
    /// Wait until the goal ends and report it (exit 3 unless the prongs are in).
    #[arg(long)]
    wait: bool,
    #[command(flatten)]
    target: Target,
}

/// `wormctl set-pressure`.
#[derive(Debug, Args)]
pub struct SetPressureArgs {
    /// The segment: its name (`rear anchor`, `rear_anchor`) or index (rear = 0).
    segment: String,
    /// Gauge pressure (kPa); above the segment's limit is refused, never clamped.
    kpa: f64,
    #[command(flatten)]
    target: Target,
}

/// `wormctl vent` / `wormctl stop`.
#[derive(Debug, Args)]
pub struct PlainArgs {
    #[command(flatten)]
    target: Target,
}

/// Connects (the state and the commands), with the daemon-absent exit code when nobody
/// serves the prefix.
pub fn connect(t: &Target) -> Result<Client> {
    Client::connect(&t.prefix).map_err(ipc_error)
}

/// Connects for commands only (no subscriber slot taken).
pub fn commander(t: &Target) -> Result<Client> {
    Client::commander(&t.prefix).map_err(ipc_error)
}

/// An ipc error as a command-line error.
pub fn ipc_error(e: IpcError) -> anyhow::Error {
    match e {
        IpcError::Absent(m) => daemon_absent(m),
        IpcError::Config(m) => bad_input(m),
        other => anyhow::anyhow!(other),
    }
}

/// Sends one command; a refusal becomes exit 3 with the daemon's reason.
fn send(c: &mut Client, cmd: Command) -> Result<softworm_ipc::Reply> {
    let r = c.command(cmd, REPLY_TIMEOUT).map_err(ipc_error)?;
    if !r.is_ok() {
        return Err(run_failed(format!("wormd refused: {}", r.message())));
    }
    Ok(r)
}

/// The worm's segment names, from the daemon.
pub fn segment_names(c: &mut Client) -> Result<Vec<String>> {
    let r = send(c, Command::new(CommandKind::Describe))?;
    Ok(r.message().split(',').map(str::to_string).collect())
}

/// Vent or stop over the safety path: one datagram to the daemon, no iceoryx2 slot, so it
/// works however many clients hold the daemon's services, and while its relay restarts.
fn safety(t: &Target, cmd: SafetyCommand) -> Result<()> {
    let (ok, message) =
        softworm_ipc::safety::send(&t.prefix, cmd, REPLY_TIMEOUT).map_err(ipc_error)?;
    if !ok {
        return Err(run_failed(format!("wormd refused: {message}")));
    }
    println!("{message}");
    Ok(())
}

/// `vent`.
pub fn vent(a: PlainArgs) -> Result<()> {
    safety(&a.target, SafetyCommand::Vent)
}

/// `stop`.
pub fn stop(a: PlainArgs) -> Result<()> {
    safety(&a.target, SafetyCommand::Stop)
}

/// `set-pressure`.
pub fn set_pressure(a: SetPressureArgs) -> Result<()> {
    if !a.kpa.is_finite() {
        return Err(bad_input(format!(
            "pressure must be a number of kPa, got {}",
            a.kpa
        )));
    }
    let mut c = commander(&a.target)?;
    let names = segment_names(&mut c)?;
    let index = match a.segment.parse::<usize>() {
        Ok(i) if i < names.len() => i,
        Ok(i) => {
            return Err(bad_input(format!(
                "segment index {i} out of range: the worm has {} ({})",
                names.len(),
                names.join(", ")
            )));
        }
        Err(_) => softworm_runtime::find_segment(&names, &a.segment).ok_or_else(|| {
            bad_input(format!(
                "unknown segment {:?}; the worm has: {}",
                a.segment,
                names.join(", ")
            ))
        })?,
    };
    let r = send(&mut c, Command::set_pressure(index as u32, a.kpa * 1e3))?;
    println!("{}", r.message());
    Ok(())
}

/// `crawl`.
pub fn crawl(a: CrawlArgs) -> Result<()> {
    if !(a.distance_mm.is_finite() && a.distance_mm >= 0.0) {
        return Err(bad_input(format!(
            "--distance-mm must be a number >= 0, got {}",
            a.distance_mm
        )));
    }
    let mut c = if a.wait {
        connect(&a.target)?
    } else {
        commander(&a.target)?
    };
    let cmd = Command {
        value: a.distance_mm * 1e-3,
        count: a.cycles,
        ..Command::new(CommandKind::Crawl)
    };
    let sent_ns = unix_ns();
    let r = send(&mut c, cmd)?;
    println!("{} (goal {})", r.message(), r.goal_id);
    if a.wait {
        wait_goal(&mut c, r.goal_id, false, sent_ns)?;
    }
    Ok(())
}

/// `insert`.
pub fn insert(a: InsertArgs) -> Result<()> {
    let deg = |v: Option<f64>| v.map_or(f64::NAN, f64::to_radians);
    let mut c = if a.wait {
        connect(&a.target)?
    } else {
        commander(&a.target)?
    };
    let cmd = Command {
        value: deg(a.hole_angle_deg),
        value2: deg(a.tolerance_deg),
        ..Command::new(CommandKind::Insert)
    };
    let sent_ns = unix_ns();
    let r = send(&mut c, cmd)?;
    println!("{} (goal {})", r.message(), r.goal_id);
    if a.wait {
        wait_goal(&mut c, r.goal_id, true, sent_ns)?;
    }
    Ok(())
}

fn unix_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}

/// Follows the state until goal `id` is no longer running. States may lag the reply (they
/// come another way): the goal counts as over once it was seen running and is no more, or
/// when it is not running in a state half a second younger than the command.
fn wait_goal(c: &mut Client, id: u64, insert: bool, sent_ns: u64) -> Result<()> {
    let mut seen = false;
    loop {
        let s = c.next_state(Duration::from_secs(2)).map_err(ipc_error)?;
        let running = s.has(flags::GOAL_RUNNING) && s.goal_id == id;
        seen |= running;
        if !running && !seen && s.unix_ns < sent_ns + 500_000_000 {
            continue;
        }
        if !running {
            let fault = s.fault();
            println!(
                "goal {id} ended: mode {}, distance {:.1} mm, cycles {}, inserted {}",
                s.mode(),
                s.distance_m * 1e3,
                s.cycles,
                s.has(flags::INSERTED)
            );
            if !fault.is_empty() {
                return Err(run_failed(format!("goal {id} faulted: {fault}")));
            }
            if insert && !s.has(flags::INSERTED) {
                return Err(run_failed(format!("goal {id} ended without the prongs in")));
            }
            return Ok(());
        }
    }
}

/// `status`.
pub fn status(a: StatusArgs) -> Result<()> {
    let mut c = connect(&a.target)?;
    let names = segment_names(&mut c)?;
    let s = c.next_state(Duration::from_secs(2)).map_err(ipc_error)?;
    if a.json {
        println!("{}", status_json(&s, &names));
    } else {
        print!("{}", status_text(&s, &names));
    }
    Ok(())
}

fn lifecycle_label(s: &WormState) -> &'static str {
    s.lifecycle().map_or("unknown", |l| l.label())
}

/// The state as one JSON object (SI units, as on the wire).
pub fn status_json(s: &WormState, names: &[String]) -> serde_json::Value {
    let segs: Vec<_> = s
        .segments()
        .iter()
        .enumerate()
        .map(|(i, g)| {
            let num = |v: f64| {
                if v.is_finite() {
                    serde_json::json!(v)
                } else {
                    serde_json::Value::Null
                }
            };
            serde_json::json!({
                "name": names.get(i).cloned().unwrap_or_default(),
                "pressure_pa": num(g.pressure_pa),
                "setpoint_pa": num(g.setpoint_pa),
                "max_pressure_pa": num(g.max_pressure_pa),
                "vented": g.vented != 0,
                "stretch": num(g.stretch),
                "diameter_m": num(g.diameter_m),
                "twist_rad": num(g.twist_rad),
                "contact": g.contact != 0,
            })
        })
        .collect();
    let fault = s.fault();
    serde_json::json!({
        "lifecycle": lifecycle_label(s),
        "mode": s.mode(),
        "stage": s.stage(),
        "time_s": s.time_s,
        "unix_ns": s.unix_ns,
        "distance_m": s.distance_m,
        "cycles": s.cycles,
        "goal_id": if s.has(flags::GOAL_RUNNING) { Some(s.goal_id) } else { None },
        "inserted": s.has(flags::INSERTED),
        "at_plate": s.has(flags::AT_PLATE),
        "tip_contact": s.has(flags::TIP_CONTACT),
        "link_connected": s.has(flags::LINK_CONNECTED),
        "link": s.link(),
        "guarded": s.has(flags::GUARDED),
        "manual_hold": s.has(flags::MANUAL_HOLD),
        "faults": if fault.is_empty() { vec![] } else { vec![fault] },
        "segments": segs,
        "health": health_json(s),
    })
}

/// The supervision's part of the state: recording, loop stalls, surfaces, what is wrong.
fn health_json(s: &WormState) -> serde_json::Value {
    use softworm_ipc::health;
    let surfaces: serde_json::Map<String, serde_json::Value> = softworm_ipc::payload::SURFACES
        .iter()
        .enumerate()
        .filter(|(i, _)| s.surface_state[*i] != 0)
        .map(|(i, n)| {
            (
                n.to_string(),
                serde_json::json!({
                    "state": softworm_ipc::payload::surface_label(s.surface_state[i]),
                    "restarts": s.surface_restarts[i],
                }),
            )
        })
        .collect();
    let problem = s.health();
    serde_json::json!({
        "ok": s.health_flags & (health::FATAL | health::RECORDING | health::SURFACE) == 0,
        "fatal": s.health_flags & health::FATAL != 0,
        "recording": softworm_ipc::payload::recording_label(s.recording),
        "loop": {
            "stalls": s.loop_stalls,
            "longest_period_s": s.loop_longest_s,
            "overruns": s.loop_overruns,
        },
        "surfaces": surfaces,
        "problem": if problem.is_empty() { serde_json::Value::Null } else { serde_json::json!(problem) },
    })
}

/// The state as a table (kPa and mm: the edges).
pub fn status_text(s: &WormState, names: &[String]) -> String {
    use std::fmt::Write;
    let mut o = String::new();
    let _ = writeln!(
        o,
        "wormd: {}, mode {}, stage {}",
        lifecycle_label(s),
        s.mode(),
        s.stage()
    );
    let _ = writeln!(
        o,
        "time {:.2} s, distance {:.1} mm, cycles {}, link {}{}",
        s.time_s,
        s.distance_m * 1e3,
        s.cycles,
        s.link(),
        if s.has(flags::GOAL_RUNNING) {
            format!(", goal {} running", s.goal_id)
        } else {
            String::new()
        }
    );
    let _ = writeln!(
        o,
        "{:<14} {:>9} {:>9} {:>7} {:>8} {:>9} {:>8} contact",
        "segment", "meas kPa", "set kPa", "limit", "stretch", "diam mm", "twist deg"
    );
    for (i, g) in s.segments().iter().enumerate() {
        let _ = writeln!(
            o,
            "{:<14} {:>9.1} {:>9.1} {:>7.0} {:>8.4} {:>9.2} {:>8.1} {}",
            names.get(i).map_or("?", String::as_str),
            g.pressure_pa / 1e3,
            g.setpoint_pa / 1e3,
            g.max_pressure_pa / 1e3,
            g.stretch,
            g.diameter_m * 1e3,
            g.twist_rad.to_degrees(),
            if g.contact != 0 { "yes" } else { "no" }
        );
    }
    let fault = s.fault();
    let _ = writeln!(
        o,
        "faults: {}",
        if fault.is_empty() { "none" } else { &fault }
    );
    let problem = s.health();
    let _ = writeln!(
        o,
        "health: {}; recording {}; loop {} stalls (longest period {:.1} ms), {} overruns",
        if problem.is_empty() { "ok" } else { &problem },
        softworm_ipc::payload::recording_label(s.recording),
        s.loop_stalls,
        s.loop_longest_s * 1e3,
        s.loop_overruns
    );
    o
}
