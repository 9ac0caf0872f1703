//! The strict real-time rule (as copper-rs has it), measured: in steady state the control
//! thread allocates nothing and never waits for a lock another thread holds, in every
//! lifecycle state: inactive, active and idle, holding a manual set-point, crawling, with the
//! link down, and faulted. A counting global allocator counts the allocations made on the
//! thread named `softworm-control`; a test thread holds every lock the loop shares while the
//! loop keeps counting iterations.
//!
//! The rig is the simulated plant behind a switch that can take its link down (polls fail
//! as a board's driver's do) or stop its samples (the controller then faults on a dropout).

#![allow(unsafe_code, missing_docs)]

use softworm_config::Scenario;
use softworm_hal::{Command, LinkInfo, PressureRig, RigBackend, RigError, Sample, SimTruth};
use softworm_runtime::*;
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

struct Counting;

static CONTROL_ALLOCS: AtomicU64 = AtomicU64::new(0);

thread_local! {
    static INSIDE: Cell<bool> = const { Cell::new(false) };
}

fn on_control_thread() -> bool {
    // `current()` is set at the thread's start; the guard stops a recursion should asking
    // ever allocate.
    INSIDE.with(|g| {
        if g.replace(true) {
            return false;
        }
        let r = std::thread::current().name() == Some("softworm-control");
        g.set(false);
        r
    })
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        if on_control_thread() {
            CONTROL_ALLOCS.fetch_add(1, Ordering::Relaxed);
        }
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        if on_control_thread() {
            CONTROL_ALLOCS.fetch_add(1, Ordering::Relaxed);
        }
        unsafe { System.realloc(p, l, n) }
    }
}

#[global_allocator]
static A: Counting = Counting;

/// What the test does to the rig.
#[derive(Default)]
struct Switch {
    link_down: AtomicBool,
    no_samples: AtomicBool,
}

struct SwitchedBackend {
    inner: SimBackend,
    switch: Arc<Switch>,
}

struct SwitchedRig {
    inner: Box<dyn PressureRig + Send>,
    switch: Arc<Switch>,
    down: Arc<str>,
}

impl RigBackend for SwitchedBackend {
    fn connect(&mut self) -> Result<Box<dyn PressureRig + Send>, RigError> {
        Ok(Box::new(SwitchedRig {
            inner: self.inner.connect()?,
            switch: self.switch.clone(),
            down: Arc::from("the cable is out"),
        }))
    }
    fn disconnect(&mut self) {}
    fn describe(&self) -> String {
        "switched simulated plant".into()
    }
}

impl PressureRig for SwitchedRig {
    fn channels(&self) -> usize {
        self.inner.channels()
    }
    fn send(&mut self, cmd: &Command) -> Result<(), RigError> {
        let r = self.inner.send(cmd);
        if self.switch.link_down.load(Ordering::Relaxed) {
            return Err(RigError::Disconnected(self.down.clone()));
        }
        r
    }
    fn poll(&mut self) -> Result<Option<Sample>, RigError> {
        let s = self.inner.poll();
        if self.switch.link_down.load(Ordering::Relaxed) {
            return Err(RigError::Disconnected(self.down.clone()));
        }
        if self.switch.no_samples.load(Ordering::Relaxed) {
            return Ok(None);
        }
        s
    }
    fn set_time(&mut self, now_s: f64) {
        self.inner.set_time(now_s);
    }
    fn sim_truth(&self) -> Option<SimTruth> {
        self.inner.sim_truth()
    }
    fn link(&self) -> LinkInfo {
        let mut l = self.inner.link();
        if self.switch.link_down.load(Ordering::Relaxed) {
            l.connected = false;
            l.status = self.down.clone();
        }
        l
    }
    fn acknowledged(&self) -> Option<Command> {
        if self.switch.link_down.load(Ordering::Relaxed) {
            None
        } else {
            self.inner.acknowledged()
        }
    }
}

fn ask(h: &Handle, r: Request) -> Reply {
    h.request_blocking(r, Duration::from_secs(15))
        .expect("the loop answers")
}

fn wait_for(h: &Handle, what: &str, f: impl Fn(&Snapshot) -> bool) -> Snapshot {
    let t0 = Instant::now();
    loop {
        let s = h.snapshot();
        if f(&s) {
            return s;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(30),
            "{what}: not within 30 s; last state {s:?}"
        );
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// Allocations on the control thread over `n` iterations (after a settling time).
fn allocations_over(h: &Handle, n: u64) -> (u64, u64) {
    std::thread::sleep(Duration::from_millis(300));
    let a0 = CONTROL_ALLOCS.load(Ordering::Relaxed);
    let i0 = h.snapshot().timing.iterations;
    let t0 = Instant::now();
    while h.snapshot().timing.iterations < i0 + n && t0.elapsed() < Duration::from_secs(60) {
        std::thread::sleep(Duration::from_millis(20));
    }
    let a1 = CONTROL_ALLOCS.load(Ordering::Relaxed);
    let i1 = h.snapshot().timing.iterations;
    (a1 - a0, i1 - i0)
}

/// Iterations over 0.6 s of which another thread held every shared lock for the first 0.5 s:
/// about 600 when the loop never waits on them, about 100 when it does.
fn iterations_while_locked(h: &Handle) -> u64 {
    let i0 = h.snapshot().timing.iterations;
    let h2 = h.clone();
    let holder =
        std::thread::spawn(move || h2.hold_shared_locks_for_test(Duration::from_millis(500)));
    holder.join().unwrap();
    // The loop publishes again once the snapshot's lock is free.
    std::thread::sleep(Duration::from_millis(100));
    let i1 = h.snapshot().timing.iterations;
    i1 - i0
}

#[test]
fn the_control_thread_neither_allocates_nor_waits_for_a_lock_in_steady_state() {
    let sc = Scenario::paper_worm();
    let switch = Arc::new(Switch::default());
    let rt = Runtime::spawn(
        RuntimeConfig {
            segments: sc.segments.clone(),
            gait: sc.gait.clone(),
            rate_hz: 1000.0,
            speed: 1.0,
            realtime: RealtimePolicy::OFF,
            recorder: None,
            autostart: false,
            supervision: Supervision::default(),
            test_hooks: TestHooks::default(),
        },
        Box::new(SwitchedBackend {
            inner: SimBackend::new(sc.plant.clone()),
            switch: switch.clone(),
        }),
    )
    .expect("runtime starts");
    let h = rt.handle();
    const N: u64 = 1500;
    let mut report = Vec::new();
    let mut check = |state: &str, h: &Handle| {
        let (allocs, iters) = allocations_over(h, N);
        let locked = iterations_while_locked(h);
        println!(
            "{state}: {allocs} allocations in {iters} iterations; {locked} iterations while another \
             thread held every shared lock for 0.5 s of 0.6 s"
        );
        report.push((state.to_string(), allocs, iters, locked));
    };

    check("unconfigured", &h);
    assert!(ask(&h, Request::Lifecycle(Transition::Configure)).ok);
    wait_for(&h, "inactive", |s| s.lifecycle == Lifecycle::Inactive);
    check("inactive", &h);
    assert!(ask(&h, Request::Lifecycle(Transition::Activate)).ok);
    check("active, idle", &h);
    let r = ask(
        &h,
        Request::SetSegmentPressure {
            segment: "rear anchor".into(),
            pressure_pa: 40e3,
        },
    );
    assert!(r.ok, "{r:?}");
    wait_for(&h, "held", |s| s.segments[0].pressure_pa > 38e3);
    check("active, a manual set-point held", &h);
    assert!(ask(&h, Request::Vent).ok);
    let r = ask(
        &h,
        Request::Crawl {
            distance_m: 0.0,
            cycles: 0,
        },
    );
    assert!(r.ok, "{r:?}");
    wait_for(&h, "crawling", |s| {
        s.mode == softworm_runtime::Mode::Running
    });
    check("active, crawling", &h);
    assert!(ask(&h, Request::Stop).ok);
    assert!(ask(&h, Request::Lifecycle(Transition::Deactivate)).ok);
    switch.link_down.store(true, Ordering::Relaxed);
    wait_for(&h, "link down", |s| !s.link.connected);
    check("inactive, the link down", &h);
    switch.link_down.store(false, Ordering::Relaxed);
    assert!(ask(&h, Request::Lifecycle(Transition::Activate)).ok);
    assert!(
        ask(
            &h,
            Request::Crawl {
                distance_m: 0.0,
                cycles: 0
            }
        )
        .ok
    );
    wait_for(&h, "crawling again", |s| {
        s.mode == softworm_runtime::Mode::Running
    });
    switch.no_samples.store(true, Ordering::Relaxed);
    wait_for(&h, "faulted and closed", |s| {
        !s.faults.is_empty() && s.lifecycle == Lifecycle::Unconfigured
    });
    check("faulted (a sensor dropout latched)", &h);

    for (state, allocs, iters, locked) in &report {
        assert!(*iters >= N, "{state}: only {iters} iterations measured");
        assert_eq!(
            *allocs, 0,
            "{state}: the control thread allocated {allocs} times in {iters} iterations"
        );
        // 0.6 s at 1 kHz; a loaded machine may lose some, a loop that waited would show ~100.
        assert!(
            *locked >= 400,
            "{state}: only {locked} iterations while the shared locks were held: the loop waits on a lock"
        );
    }
    rt.shutdown();
}
