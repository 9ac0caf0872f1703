//! Hardware-in-the-loop under load: both cores saturated by other processes, the gait over a
//! real pty through `wormctl drive` against `wormctl rig`, ten runs with the control loop, the
//! driver and the board at real-time priority (SCHED_FIFO), then ten without. With it, every
//! run must complete without a watchdog trip or fault; without it, the test only reports what
//! happened (the point of the priority is that this can go wrong).

mod support;

use std::process::{Child, Command, Stdio};
use support::{Rig, link_in};

/// Busy loops at normal priority, one per core; killed when dropped.
struct Load(Vec<Child>);

impl Load {
    fn saturate() -> Load {
        let n = std::thread::available_parallelism().map_or(2, |n| n.get());
        Load(
            (0..n)
                .map(|_| {
                    Command::new("sh")
                        .args(["-c", "while :; do :; done"])
                        .stdout(Stdio::null())
                        .spawn()
                        .expect("start a busy loop")
                })
                .collect(),
        )
    }
}

impl Drop for Load {
    fn drop(&mut self) {
        for c in &mut self.0 {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// One run: a fresh rig, one crawl cycle. Returns (ok, what the drive printed).
fn run_once(realtime: bool, seed: u64) -> (bool, String) {
    let dir = tempfile::tempdir().unwrap();
    let link = link_in(dir.path());
    let seed = seed.to_string();
    let mut rig_args = vec!["--transport", "serial", "--link", &link, "--seed", &seed];
    if realtime {
        rig_args.extend(["--realtime", "70"]);
    }
    let _rig = Rig::start(&rig_args);
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_wormctl"));
    cmd.args([
        "drive",
        "--transport",
        "serial",
        "--device",
        &link,
        "--cycles",
        "1",
    ]);
    if !realtime {
        cmd.arg("--no-realtime");
    }
    let out = cmd.output().unwrap();
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    let ok = out.status.success()
        && text.contains("cycle 1 done")
        && !text.contains("FAULT")
        && text.contains(", 0 disconnects");
    (ok, text)
}

fn fifo_permitted() -> bool {
    std::thread::spawn(|| softworm_runtime::promote_current_thread(1).is_ok())
        .join()
        .unwrap_or(false)
}

#[test]
fn under_load_the_realtime_gait_completes_ten_of_ten() {
    if !fifo_permitted() {
        println!(
            "skipped: SCHED_FIFO is not permitted here (needs CAP_SYS_NICE or an RLIMIT_RTPRIO)"
        );
        return;
    }
    let _load = Load::saturate();
    let mut rt_ok = 0;
    let mut failures = Vec::new();
    for i in 0..10 {
        let (ok, text) = run_once(true, i);
        if ok {
            rt_ok += 1;
        } else {
            failures.push(text);
        }
    }
    let mut plain_ok = 0;
    let mut plain_faults = Vec::new();
    for i in 0..10 {
        let (ok, text) = run_once(false, 100 + i);
        if ok {
            plain_ok += 1;
        } else {
            let why = text
                .lines()
                .find(|l| l.contains("FAULT"))
                .or_else(|| text.lines().find(|l| l.contains("error")))
                .unwrap_or("no cycle");
            plain_faults.push(why.trim().to_string());
        }
    }
    println!("under load, real-time priority: {rt_ok} of 10 runs completed");
    println!(
        "under load, normal priority: {plain_ok} of 10 runs completed; failures: {plain_faults:?}"
    );
    assert_eq!(
        rt_ok,
        10,
        "real-time runs that failed:\n{}",
        failures.join("\n---\n")
    );
}
