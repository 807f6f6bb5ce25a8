//! The wall clock: the fixed-period control loop, its scheduling (real-time priority, CPU
//! pinning) and the precise wait between ticks, on a [`WallClock`] ([`SystemClock`] for a
//! robot; a scripted clock makes the loop's waits, deadlines and catch-up testable).

use super::*;

/// The time source of the wall-clock loop: [`SystemClock`] on a robot; a scripted one lets a
/// test drive the loop's waits, deadline accounting and catch-up without real time
/// (see `run_episode_with_clock`).
pub trait WallClock {
    /// Time since a fixed origin (any: the loop uses differences only).
    fn now(&mut self) -> Duration;
    /// Sleep about `d` (the OS may overrun it).
    fn sleep(&mut self, d: Duration);
    /// One step of a busy wait, for the precise end of a wait.
    fn spin(&mut self);
}

/// The OS's monotonic clock, `std::thread::sleep` and `std::hint::spin_loop`.
#[derive(Debug, Clone, Copy)]
pub struct SystemClock {
    origin: std::time::Instant,
}

impl SystemClock {
    /// A clock whose origin is now.
    pub fn new() -> Self {
        SystemClock {
            origin: std::time::Instant::now(),
        }
    }
}

impl Default for SystemClock {
    fn default() -> Self {
        Self::new()
    }
}

impl WallClock for SystemClock {
    fn now(&mut self) -> Duration {
        self.origin.elapsed()
    }
    fn sleep(&mut self, d: Duration) {
        std::thread::sleep(d);
    }
    fn spin(&mut self) {
        std::hint::spin_loop();
    }
}

/// Sleep until `deadline`, busy-waiting its last `spin` for precision.
fn wait_until(clock: &mut dyn WallClock, deadline: Duration, spin: Duration) {
    loop {
        let now = clock.now();
        if now >= deadline {
            return;
        }
        let left = deadline - now;
        if left > spin {
            clock.sleep(left - spin);
        } else {
            clock.spin();
        }
    }
}

/// Apply the configured real-time priority and CPU pinning to the calling thread; returns one
/// line per setting saying what happened.
#[cfg(target_os = "linux")]
fn schedule_current_thread(cfg: &crate::RealtimeConfig) -> Vec<String> {
    let mut out = Vec::new();
    if let Some(p) = cfg.fifo_priority {
        let param = libc::sched_param {
            sched_priority: p.clamp(1, 99),
        };
        // SAFETY: plain syscall on the calling thread (pid 0) with a valid parameter struct.
        let r = unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) };
        out.push(if r == 0 {
            format!("SCHED_FIFO priority {}", param.sched_priority)
        } else {
            format!("SCHED_FIFO failed: {}", std::io::Error::last_os_error())
        });
    }
    if let Some(cpu) = cfg.cpu {
        let set_size = 8 * std::mem::size_of::<libc::cpu_set_t>();
        if cpu >= set_size {
            out.push(format!(
                "pinning to cpu {cpu} failed: a CPU set holds CPUs 0 to {}",
                set_size - 1
            ));
            return out;
        }
        // SAFETY: a zeroed cpu_set_t is a valid empty set; CPU_SET writes inside it (`cpu` is
        // within the set, checked above).
        let r = unsafe {
            let mut set: libc::cpu_set_t = std::mem::zeroed();
            libc::CPU_SET(cpu, &mut set);
            libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set)
        };
        out.push(if r == 0 {
            format!("pinned to cpu {cpu}")
        } else {
            format!(
                "pinning to cpu {cpu} failed: {}",
                std::io::Error::last_os_error()
            )
        });
    }
    out
}

#[cfg(not(target_os = "linux"))]
fn schedule_current_thread(cfg: &crate::RealtimeConfig) -> Vec<String> {
    if cfg.fifo_priority.is_some() || cfg.cpu.is_some() {
        vec!["real-time priority and pinning are only supported on Linux".into()]
    } else {
        Vec::new()
    }
}

/// The fixed-period wall-clock loop on `clock`; returns the number of ticks run.
pub(super) fn drive_wall(
    rt: &mut Runtime<'_>,
    backend: &mut dyn RobotBackend,
    link: &mut ReasonerLink<'_>,
    cfg: &RuntimeConfig,
    max_ticks: u64,
    clock: &mut dyn WallClock,
) -> u64 {
    let period_us = rt.periods.control_us;
    let period = Duration::from_micros(period_us);
    let spin = Duration::from_micros(cfg.realtime.spin_us);
    let slack = period.mul_f64(cfg.safety.deadline_slack);
    rt.tel.scheduling = schedule_current_thread(&cfg.realtime);
    let start = clock.now();
    let mut k = 0u64;
    let mut ran = 0u64;
    while k < max_ticks {
        let deadline = start + Duration::from_micros(period_us * k);
        wait_until(clock, deadline, spin);
        let woke = clock.now();
        let late = woke.saturating_sub(deadline);
        rt.lat[Loop::Wakeup as usize].record(late.as_secs_f64() * 1e6);
        let r = rt.tick(k, backend, link);
        let compute = clock.now().saturating_sub(woke);
        ran += 1;
        if let Err(e) = r {
            rt.fail(backend, e);
        }
        let t = Instant::from_micros(k * period_us);
        rt.note_deadline(t, late > slack || compute > period);
        if rt.end.is_some() {
            break;
        }
        // Catch up after an overrun: skip the ticks whose time has passed, counting each.
        let now_k = (clock.now().saturating_sub(start).as_micros() as u64) / period_us;
        let next = (k + 1).max(now_k);
        for _ in k + 1..next {
            rt.note_deadline(t, true);
        }
        if let Err(e) = rt.advance(backend, next - k) {
            rt.fail(backend, e);
            break;
        }
        k = next;
    }
    ran
}
