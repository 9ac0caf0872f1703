//! The driver's rig as a control loop uses it: `send`, `poll`, `link` and `acknowledged`
//! every period allocate nothing, with the board connected and with the link down (a
//! counting global allocator counts the allocations of the thread that plays the loop).

#![allow(unsafe_code, missing_docs)]

mod support;

use softworm_drivers::{BoardDriver, DriverConfig, SerialTransport};
use softworm_hal::{Command, PressureRig};
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};
use support::{PtyBoard, Wire, eventually, runtime};

struct Counting;
static ALLOCS: AtomicU64 = AtomicU64::new(0);
thread_local! {
    static COUNTED: Cell<bool> = const { Cell::new(false) };
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        if COUNTED.with(Cell::get) {
            ALLOCS.fetch_add(1, Ordering::Relaxed);
        }
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        if COUNTED.with(Cell::get) {
            ALLOCS.fetch_add(1, Ordering::Relaxed);
        }
        unsafe { System.realloc(p, l, n) }
    }
}

#[global_allocator]
static A: Counting = Counting;

/// `n` periods of 1 ms as a loop does them; the allocations they made.
fn periods(rig: &mut softworm_drivers::DriverRig, n: u32, cmd: &Command) -> u64 {
    COUNTED.with(|c| c.set(true));
    let a0 = ALLOCS.load(Ordering::Relaxed);
    let mut next = Instant::now();
    for _ in 0..n {
        let _ = rig.poll();
        let _ = rig.send(cmd);
        let _ = rig.acknowledged();
        let l = rig.link();
        std::hint::black_box(&l);
        next += Duration::from_millis(1);
        if let Some(d) = next.checked_duration_since(Instant::now()) {
            std::thread::sleep(d);
        }
    }
    let a = ALLOCS.load(Ordering::Relaxed) - a0;
    COUNTED.with(|c| c.set(false));
    a
}

#[test]
fn a_loop_on_the_driver_rig_allocates_nothing_connected_or_with_the_link_down() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("board");
    let board = PtyBoard::start(&path, Wire::Serial);
    let rt = runtime();
    let driver = BoardDriver::spawn_on(
        rt.handle(),
        SerialTransport::new(&path),
        DriverConfig::uniform(4, 150e3),
    )
    .unwrap();
    let mut rig = driver.rig();
    let mut cmd = Command::VENT_ALL;
    cmd.vent_mask &= !1;
    cmd.setpoint_pa[0] = 30e3;
    // Up and polled (its liveness).
    let t0 = Instant::now();
    while !rig.is_connected() && t0.elapsed() < Duration::from_secs(15) {
        let _ = rig.poll();
        std::thread::sleep(Duration::from_millis(1));
    }
    assert!(rig.is_connected());
    let _ = periods(&mut rig, 300, &cmd);
    let connected = periods(&mut rig, 2000, &cmd);
    // The board goes away: the loop goes on polling a link that is down.
    drop(board);
    assert!(eventually(Duration::from_secs(10), || {
        let _ = rig.poll();
        !rig.is_connected()
    }));
    let _ = periods(&mut rig, 300, &cmd);
    let down = periods(&mut rig, 2000, &cmd);
    println!(
        "driver rig: {connected} allocations in 2000 connected periods, {down} with the link down"
    );
    assert_eq!(connected, 0, "allocations while connected");
    assert_eq!(down, 0, "allocations with the link down");
    drop(rig);
    rt.block_on(driver.shutdown());
}
