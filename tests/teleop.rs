//! The real `wormctl teleop` in tmux (send-keys, capture-pane) against `wormd` on the
//! simulated worm: raise a segment and see its gauge rise, vent all and see it fall, step the
//! gait one phase, kill the TUI and see the daemon vent. Measures key press -> command applied
//! in the daemon (p50, p99) and the TUI's CPU share, and prints them.

#[path = "support/operator.rs"]
mod daemon;

use daemon::{prefix, start, wait_until};
use softworm_ipc::Client;
use std::process::Command;
use std::time::{Duration, Instant};

struct Tmux {
    socket: String,
}

impl Tmux {
    fn run(&self, args: &[&str]) -> std::process::Output {
        Command::new("tmux")
            .arg("-L")
            .arg(&self.socket)
            .args(args)
            .output()
            .expect("tmux")
    }

    fn keys(&self, keys: &[&str]) {
        let mut a = vec!["send-keys", "-t", "tui"];
        a.extend_from_slice(keys);
        assert!(self.run(&a).status.success());
    }

    fn screen(&self) -> String {
        String::from_utf8_lossy(&self.run(&["capture-pane", "-p", "-t", "tui"]).stdout).into_owned()
    }

    /// Waits for the screen to satisfy `f`; panics with the screen.
    fn wait<T>(&self, what: &str, limit: Duration, f: impl Fn(&str) -> Option<T>) -> T {
        let t0 = Instant::now();
        loop {
            let s = self.screen();
            if let Some(v) = f(&s) {
                return v;
            }
            assert!(
                t0.elapsed() < limit,
                "{what}: not within {limit:?}; screen:\n{s}"
            );
            std::thread::sleep(Duration::from_millis(20));
        }
    }
}

impl Drop for Tmux {
    fn drop(&mut self) {
        let _ = self.run(&["kill-server"]);
    }
}

/// The measured pressure (kPa) shown on segment `n`'s line (`>1 rear anchor  12.3 / 15.0`).
fn measured_kpa(screen: &str, name: &str) -> Option<f64> {
    let line = screen
        .lines()
        .find(|l| l.contains(name) && l.contains(" / "))?;
    let after = &line[line.find(name)? + name.len()..];
    after.split_whitespace().next()?.parse().ok()
}

/// The gauge percentage under segment `name`'s line.
fn gauge_pct(screen: &str, name: &str) -> Option<f64> {
    let mut lines = screen.lines();
    lines.find(|l| l.contains(name) && l.contains(" / "))?;
    let g = lines.next()?;
    let i = g.find("% of limit")?;
    g[..i].split_whitespace().last()?.parse().ok()
}

fn field<'a>(screen: &'a str, key: &str) -> Option<&'a str> {
    let i = screen.find(key)? + key.len();
    screen[i..].split(" |").next().map(str::trim)
}

fn cpu_ticks(pid: u32) -> Option<u64> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    let rest = &stat[stat.rfind(')')? + 2..];
    let f: Vec<&str> = rest.split_whitespace().collect();
    Some(f.get(11)?.parse::<u64>().ok()? + f.get(12)?.parse::<u64>().ok()?)
}

/// The `wormctl` process in the pane (tmux may start it under a shell).
fn tui_pid(t: &Tmux) -> u32 {
    let out = t.run(&["list-panes", "-t", "tui", "-F", "#{pane_pid}"]);
    let pid: u32 = String::from_utf8_lossy(&out.stdout).trim().parse().unwrap();
    let comm = |p: u32| std::fs::read_to_string(format!("/proc/{p}/comm")).unwrap_or_default();
    if comm(pid).trim() == "wormctl" {
        return pid;
    }
    let children = std::fs::read_to_string(format!("/proc/{pid}/task/{pid}/children")).unwrap();
    children
        .split_whitespace()
        .filter_map(|c| c.parse().ok())
        .find(|&c| comm(c).trim() == "wormctl")
        .expect("wormctl under the pane's shell")
}

fn percentile(v: &mut [f64], q: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * q).round() as usize]
}

#[test]
fn teleop_in_tmux_drives_the_daemon() {
    if Command::new("tmux").arg("-V").output().is_err() {
        println!("skipped: no tmux");
        return;
    }
    let p = prefix("teleop");
    let _d = start(&p, &["--autostart", "--speed", "2"]);
    let t = Tmux {
        socket: format!("swtest-{}", std::process::id()),
    };
    let cmd = format!("{} teleop --prefix {p}", daemon::wormctl().display());
    let ok = t
        .run(&[
            "new-session",
            "-d",
            "-s",
            "tui",
            "-x",
            "80",
            "-y",
            "24",
            &cmd,
        ])
        .status
        .success();
    assert!(ok, "tmux new-session");
    // A capture can catch a frame half drawn: wait for all of it.
    let s = t.wait("the TUI shows the daemon", Duration::from_secs(10), |s| {
        let whole = s.contains("softworm teleop active")
            && s.contains("rear anchor")
            && s.contains("twister")
            && s.contains("SPACE:vent all");
        whole.then(|| s.to_string())
    });
    assert!(s.lines().count() <= 24 && s.lines().all(|l| l.chars().count() <= 80));

    // Raise the rear anchor four notches (5 kPa each): its gauge rises.
    t.keys(&["1", "Up", "Up", "Up", "Up"]);
    let kpa = t.wait("rear anchor at 20 kPa", Duration::from_secs(10), |s| {
        measured_kpa(s, "rear anchor").filter(|v| (v - 20.0).abs() < 1.5)
    });
    let pct = gauge_pct(&t.screen(), "rear anchor").unwrap();
    assert!(pct >= 12.0, "gauge {pct}% at {kpa} kPa of 150");
    // Above its limit: refused with the reason on screen, never clamped.
    t.keys(&["2"]);
    for _ in 0..25 {
        t.keys(&["Up"]);
    }
    t.wait("the refusal is shown", Duration::from_secs(10), |s| {
        s.contains("refused").then_some(())
    });
    // Space: vent all, and the gauges fall.
    t.keys(&["Space"]);
    t.wait("everything vented", Duration::from_secs(10), |s| {
        let r = measured_kpa(s, "rear anchor")?;
        let e = measured_kpa(s, "extender")?;
        (r < 2.0 && e < 2.0 && gauge_pct(s, "rear anchor")? < 2.0).then_some(())
    });

    // Step the gait one phase: it pauses at the next stage; again: the stage after.
    let before = field(&t.screen(), "stage ").unwrap().to_string();
    t.keys(&["n"]);
    let first = t.wait("one phase stepped", Duration::from_secs(20), |s| {
        let st = field(s, "stage ")?;
        (s.contains("mode paused") && st != before).then(|| st.to_string())
    });
    std::thread::sleep(Duration::from_millis(500));
    assert_eq!(
        field(&t.screen(), "stage ").unwrap(),
        first,
        "paused stays put"
    );
    t.keys(&["n"]);
    let second = t.wait("the next phase", Duration::from_secs(20), |s| {
        let st = field(s, "stage ")?;
        (s.contains("mode paused") && st != first).then(|| st.to_string())
    });
    println!("stepped: {before} -> {first} -> {second}");
    t.keys(&["s"]);
    t.wait("stopped", Duration::from_secs(10), |s| {
        s.contains("mode stopped").then_some(())
    });

    // Key press -> command applied in the daemon, seen over iceoryx2 (the set-point moves).
    let mut c = Client::connect(&p).unwrap();
    let mut lat = Vec::new();
    t.keys(&["1"]);
    for i in 0..40 {
        let before = c.next_state(Duration::from_secs(2)).unwrap().segments()[0].setpoint_pa;
        let t0 = Instant::now();
        t.keys(&[if i % 2 == 0 { "Up" } else { "Down" }]);
        wait_until("the set-point moves", Duration::from_secs(5), || {
            let s = c.next_state(Duration::from_secs(2)).ok()?;
            (s.segments()[0].setpoint_pa != before).then_some(())
        });
        lat.push(t0.elapsed().as_secs_f64() * 1e3);
        // Let the ramp finish so the next press starts from rest.
        std::thread::sleep(Duration::from_millis(80));
    }
    let (p50, p99) = (percentile(&mut lat, 0.5), percentile(&mut lat, 0.99));
    println!(
        "key press -> command applied (tmux send-keys to set-point change over iceoryx2, {} presses): p50 {p50:.1} ms, p99 {p99:.1} ms, max {:.1} ms",
        lat.len(),
        lat.last().unwrap()
    );

    // The TUI's CPU share while it redraws at 50 Hz.
    let pid = tui_pid(&t);
    let hz = 100.0; // USER_HZ on Linux
    let (c0, w0) = (cpu_ticks(pid).unwrap(), Instant::now());
    std::thread::sleep(Duration::from_secs(3));
    let (c1, w1) = (cpu_ticks(pid).unwrap(), w0.elapsed());
    let share = (c1 - c0) as f64 / hz / w1.as_secs_f64() * 100.0;
    println!(
        "teleop CPU share at 50 Hz redraw: {share:.1} % of one core (over {:.1} s)",
        w1.as_secs_f64()
    );

    // Hold a pressure, then kill the TUI without a goodbye: the daemon vents.
    t.keys(&["Up", "Up"]);
    wait_until("held", Duration::from_secs(5), || {
        let s = c.next_state(Duration::from_secs(2)).ok()?;
        (s.segments()[0].setpoint_pa >= 10e3 && s.has(softworm_ipc::flags::GUARDED)).then_some(())
    });
    let killed = Instant::now();
    assert!(
        Command::new("kill")
            .args(["-9", &pid.to_string()])
            .status()
            .unwrap()
            .success()
    );
    let after = wait_until("the daemon vents", Duration::from_secs(3), || {
        let s = c.next_state(Duration::from_secs(2)).ok()?;
        (s.segments()[0].vented != 0).then(|| killed.elapsed())
    });
    println!(
        "TUI killed: everything vented {:.0} ms later (guard 500 ms)",
        after.as_secs_f64() * 1e3
    );
    assert!(after < Duration::from_millis(900), "{after:?}");
}
