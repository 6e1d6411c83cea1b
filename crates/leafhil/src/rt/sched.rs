//! Real-time set-up of the loop thread, each step best effort: `mlockall`, a pre-faulted
//! stack, SCHED_FIFO through `thread-priority`, CPU affinity. What is not granted comes back
//! as a one-line warning that says how to grant it.

use thread_priority::{
    RealtimeThreadSchedulePolicy, ThreadPriority, ThreadPriorityValue, ThreadSchedulePolicy,
    set_thread_priority_and_policy, thread_native_id,
};

/// The loop thread's real-time set-up (the HIL config's `[realtime]` table): memory locked,
/// SCHED_FIFO, a CPU of its own.
#[derive(Debug, Clone, Copy, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RtSetup {
    /// SCHED_FIFO priority 1..=99. Default 80 (above kernel threads' default 50).
    pub priority: u8,
    /// CPU to pin the loop to. Default: the last CPU.
    pub cpu: Option<usize>,
    /// Lock all memory (mlockall). Default true.
    pub lock_memory: bool,
    /// Switch the real-time set-up off entirely (tests, CI). Default false.
    pub disabled: bool,
    /// Hybrid wait \[µs\]: sleep to this long before each deadline, then spin on the clock.
    /// 0 (default) sleeps to the deadline. Costs the loop's core up to this long a cycle;
    /// at most half the cycle.
    pub spin_us: u32,
}

impl Default for RtSetup {
    fn default() -> Self {
        Self {
            priority: 80,
            cpu: None,
            lock_memory: true,
            disabled: false,
            spin_us: 0,
        }
    }
}

/// Touches `KIB` KiB of stack so the loop never page-faults on it.
#[inline(never)]
fn prefault_stack() {
    const KIB: usize = 256;
    let mut buf = [0u8; KIB * 1024];
    for i in (0..buf.len()).step_by(4096) {
        buf[i] = 1;
    }
    std::hint::black_box(&mut buf);
}

/// Applies the set-up to the calling thread; returns warnings for what was not granted.
pub fn apply(s: &RtSetup) -> Vec<String> {
    let mut warn = Vec::new();
    if s.disabled {
        return warn;
    }
    if s.lock_memory {
        // SAFETY: plain syscall with flag constants.
        let r = unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) };
        if r != 0 {
            warn.push(format!(
                "memory not locked (mlockall: {}): raise the memlock limit (`ulimit -l unlimited`, limits.conf) or run as root",
                std::io::Error::last_os_error()
            ));
        }
    }
    prefault_stack();
    let prio =
        ThreadPriorityValue::try_from(s.priority.clamp(1, 99)).map(ThreadPriority::Crossplatform);
    match prio {
        Ok(p) => {
            if let Err(e) = set_thread_priority_and_policy(
                thread_native_id(),
                p,
                ThreadSchedulePolicy::Realtime(RealtimeThreadSchedulePolicy::Fifo),
            ) {
                warn.push(format!(
                    "SCHED_FIFO {} not granted ({e:?}): raise the rtprio limit (`ulimit -r 99`, limits.conf) or run as root",
                    s.priority
                ));
            }
        }
        Err(e) => warn.push(format!("priority {} invalid: {e:?}", s.priority)),
    }
    let ncpu = online_cpus();
    let cpu = s.cpu.unwrap_or(ncpu - 1);
    if cpu >= ncpu {
        warn.push(format!(
            "CPU {cpu} does not exist ({ncpu} online): not pinned"
        ));
    } else {
        // SAFETY: a zeroed cpu_set_t is a valid empty set; CPU_SET indexes inside it.
        let r = unsafe {
            let mut set: libc::cpu_set_t = std::mem::zeroed();
            libc::CPU_SET(cpu, &mut set);
            libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set)
        };
        if r != 0 {
            warn.push(format!(
                "not pinned to CPU {cpu}: {}",
                std::io::Error::last_os_error()
            ));
        }
    }
    warn
}

/// The CPUs online (at least 1), as `sysconf` counts them: the whole machine, not this
/// thread's affinity, so that a CPU named in the config is checked against what exists.
fn online_cpus() -> usize {
    // SAFETY: sysconf with a constant name.
    let n = unsafe { libc::sysconf(libc::_SC_NPROCESSORS_ONLN) };
    usize::try_from(n).unwrap_or(1).max(1)
}

/// The CPU the loop is pinned to under `s` (the last one unless configured), if it exists.
pub fn loop_cpu(s: &RtSetup) -> Option<usize> {
    let ncpu = online_cpus();
    let cpu = s.cpu.unwrap_or(ncpu - 1);
    (cpu < ncpu && !s.disabled).then_some(cpu)
}

/// Keeps the calling thread off `cpu` (a helper thread beside the loop: the console's
/// server). With one CPU there is nowhere else to go and nothing changes; returns whether
/// the affinity was set.
pub fn keep_off(cpu: usize) -> bool {
    let ncpu = online_cpus();
    if ncpu < 2 {
        return false;
    }
    // SAFETY: a zeroed cpu_set_t is a valid empty set; CPU_SET indexes inside it.
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        let setsize = usize::try_from(libc::CPU_SETSIZE).unwrap_or(0);
        for c in (0..ncpu.min(setsize)).filter(|&c| c != cpu) {
            libc::CPU_SET(c, &mut set);
        }
        libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) == 0
    }
}

/// CPU time the calling thread has used \[ns\] (CLOCK_THREAD_CPUTIME_ID): what the loop costs
/// its core, spinning included.
pub fn thread_cpu_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: a valid pointer to a timespec; the clock exists on every Linux.
    unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    crate::num::ns_of_timespec(ts.tv_sec, ts.tv_nsec)
}
