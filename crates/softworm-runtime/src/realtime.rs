//! Real-time scheduling for the control thread, where the system permits it.

/// What the control thread asks of the scheduler.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct RealtimePolicy {
    /// SCHED_FIFO priority (1-99); 0 = normal scheduling.
    pub fifo_priority: u8,
    /// Lock the process's memory (no page faults in the loop).
    pub lock_memory: bool,
    /// With SCHED_FIFO granted, sleep until this long before each period starts and spin
    /// the rest (us): a sleeping thread's wake-up on a virtual machine is late by tens of
    /// microseconds, which the jitter budget cannot afford. Costs about this fraction of a
    /// core (100 us of 1 ms: 10 %). 0 = sleep only.
    pub spin_us: u32,
}

impl Default for RealtimePolicy {
    fn default() -> Self {
        Self {
            fifo_priority: 80,
            lock_memory: true,
            spin_us: 100,
        }
    }
}

impl RealtimePolicy {
    /// Normal scheduling, nothing locked.
    pub const OFF: RealtimePolicy = RealtimePolicy {
        fifo_priority: 0,
        lock_memory: false,
        spin_us: 0,
    };
}

/// Puts the calling thread under SCHED_FIFO at `priority` (1-99), e.g. a driver's I/O
/// threads, which must keep a board's heartbeat going under load; says why when it cannot.
pub fn promote_current_thread(priority: u8) -> Result<(), String> {
    use thread_priority::{
        RealtimeThreadSchedulePolicy, ThreadPriority, ThreadPriorityValue, ThreadSchedulePolicy,
        set_thread_priority_and_policy, thread_native_id,
    };
    let prio = ThreadPriorityValue::try_from(priority.clamp(1, 99))
        .map(ThreadPriority::Crossplatform)
        .unwrap_or(ThreadPriority::Max);
    set_thread_priority_and_policy(
        thread_native_id(),
        prio,
        ThreadSchedulePolicy::Realtime(RealtimeThreadSchedulePolicy::Fifo),
    )
    .map_err(|e| format!("SCHED_FIFO {priority} not permitted ({e:?})"))
}

/// What was granted: (SCHED_FIFO, memory locked, warnings to log).
pub(crate) fn apply(policy: RealtimePolicy) -> (bool, bool, Vec<String>) {
    let mut warnings = Vec::new();
    let mut fifo = false;
    if policy.fifo_priority > 0 {
        match promote_current_thread(policy.fifo_priority) {
            Ok(()) => fifo = true,
            Err(e) => warnings.push(format!(
                "real-time priority: {e}: the control loop runs at normal priority and may be \
                 delayed by other load; grant CAP_SYS_NICE or LimitRTPRIO (see \
                 launch-scripts/wormd.service)"
            )),
        }
    }
    let mut locked = false;
    if policy.lock_memory {
        use nix::sys::mman::{MlockAllFlags, mlockall};
        match mlockall(MlockAllFlags::MCL_CURRENT | MlockAllFlags::MCL_FUTURE) {
            Ok(()) => locked = true,
            Err(e) => warnings.push(format!(
                "memory locking not permitted ({e}): page faults may delay the loop; raise \
                 LimitMEMLOCK (see launch-scripts/wormd.service)"
            )),
        }
    }
    (fifo, locked, warnings)
}
