//! The contextslam scenario on a Cortex-M4F: the MPS2 with the AN386 image, under QEMU.
//!
//! Runs `contextslam_scenario::run` once and prints, over semihosting, the scenario's own
//! lines (`phase <name> <hex>`, `checksum <hex>`, summaries) and the target's figures: the FPU
//! access bits, the stack peak (the reset handler paints the stack, see `Cargo.toml`), and the
//! instructions of every filter update, counted with QEMU's `-icount shift=0` through the CMSDK
//! timer (see [`timer`]). It then exits QEMU with status 0, or 1 when anything failed.
//!
//! Nothing here formats with `core::fmt`: the scenario's `text::Line` writes numbers itself,
//! so the firmware links no formatting code and no panic path (`scripts/firmware-check`
//! checks the ELF for one).

#![no_std]
#![no_main]

use contextslam_scenario::text::{LINE_CAPACITY, Line, Sink};
use contextslam_scenario::world::READINGS;
use contextslam_scenario::{MEMORY_BYTES, Meter, STACK_BUFFER_BYTES, ScenarioMemory};
use core::panic::PanicInfo;
use cortex_m_rt::{ExceptionFrame, entry, exception};
use cortex_m_semihosting::debug::{self, EXIT_FAILURE, EXIT_SUCCESS};

/// Semihosting output: each line as one `SYS_WRITE0` call (a NUL-terminated string).
struct Semihosting;

impl Sink for Semihosting {
    fn write_line(&mut self, line: &[u8]) {
        let mut buf = [0u8; LINE_CAPACITY + 1];
        // A line is at most LINE_CAPACITY bytes; the last byte of `buf` stays NUL.
        for (d, &s) in buf.iter_mut().zip(line.iter().take(LINE_CAPACITY)) {
            // An embedded NUL would end the string early: none is ever written, but be exact.
            *d = if s == 0 { b'?' } else { s };
        }
        // SAFETY: SYS_WRITE0 reads the NUL-terminated string at the address in r1 and writes
        // it to the host's console; `buf` is live for the call and ends with a NUL.
        unsafe {
            cortex_m_semihosting::syscall1!(WRITE0, buf.as_ptr());
        }
    }
}

/// The CMSDK APB timer 0 of the MPS2 (at 0x4000_0000), clocked at 25 MHz, counting down.
///
/// With `-icount shift=0` QEMU advances virtual time by exactly 1 ns per guest instruction,
/// and reads of a device's register happen at an exact instruction count; the timer then ticks
/// once per 40 instructions. [`calibrate`] measures that ratio on a loop of known length rather
/// than assuming it.
mod timer {
    const BASE: usize = 0x4000_0000;
    const CTRL: *mut u32 = BASE as *mut u32;
    const VALUE: *mut u32 = (BASE + 0x4) as *mut u32;
    const RELOAD: *mut u32 = (BASE + 0x8) as *mut u32;

    /// Starts the timer free-running from `u32::MAX` (it wraps after 2³² ticks, 172 s of
    /// virtual time: far beyond the scenario).
    pub fn start() {
        // SAFETY: CTRL, RELOAD and VALUE are the registers of the CMSDK timer the MPS2 maps
        // at 0x4000_0000; nothing else in this program uses that timer, and writing them has
        // no effect on memory.
        unsafe {
            core::ptr::write_volatile(CTRL, 0);
            core::ptr::write_volatile(RELOAD, u32::MAX);
            core::ptr::write_volatile(VALUE, u32::MAX);
            core::ptr::write_volatile(CTRL, 1);
        }
    }

    /// The current count (decreasing).
    #[inline(always)]
    pub fn now() -> u32 {
        // SAFETY: VALUE is a read-only-in-effect register of the timer (see `start`); reading
        // it has no side effect.
        unsafe { core::ptr::read_volatile(VALUE) }
    }
}

/// `n` iterations of a two-instruction loop (`subs`, `bne`): exactly `2n` instructions.
#[inline(always)]
fn spin(n: u32) {
    // SAFETY: touches only the register it is given; no memory, no stack.
    unsafe {
        core::arch::asm!(
            "2:",
            "subs {0}, #1",
            "bne 2b",
            inout(reg) n.max(1) => _,
            options(nomem, nostack),
        );
    }
}

/// Instructions per timer tick, as a ratio `(instructions, ticks)`, from two loops of known
/// length: their difference cancels the fixed cost of the reads around them.
fn calibrate() -> (u64, u64) {
    const SHORT: u32 = 100_000;
    const LONG: u32 = 1_100_000;
    let t0 = timer::now();
    spin(SHORT);
    let t1 = timer::now();
    spin(LONG);
    let t2 = timer::now();
    let short = t0.wrapping_sub(t1);
    let long = t1.wrapping_sub(t2);
    let insns = 2 * u64::from(LONG - SHORT);
    (insns, u64::from(long.saturating_sub(short)))
}

/// Times each `ContextSlam::process` call; keeps those that were filter updates.
struct TimerMeter {
    started: u32,
    ticks: [u32; READINGS],
    count: usize,
}

impl Meter for TimerMeter {
    #[inline(always)]
    fn begin(&mut self) {
        self.started = timer::now();
    }

    #[inline(always)]
    fn end(&mut self, updated: bool) {
        let t = timer::now();
        if updated {
            if let Some(slot) = self.ticks.get_mut(self.count) {
                *slot = self.started.wrapping_sub(t);
            }
            self.count = self.count.saturating_add(1);
        }
    }
}

/// The timing of an empty `begin`/`end` pair (ticks), subtracted from every update.
fn meter_overhead() -> u32 {
    let mut m = TimerMeter {
        started: 0,
        ticks: [0; READINGS],
        count: 0,
    };
    m.begin();
    m.end(true);
    m.ticks.first().copied().unwrap_or(0)
}

unsafe extern "C" {
    /// Top of the stack (cortex-m-rt's linker script).
    static _stack_start: u32;
    /// Lowest address the stack may reach: the end of `.bss`/`.uninit`.
    static _stack_end: u32;
}

/// The value cortex-m-rt's reset handler paints the stack region with.
const PAINT: u32 = 0xcccc_cccc;

/// Bytes of stack ever used: from the top of the stack down to the lowest word that no longer
/// holds the paint, and the size of the painted region.
fn stack_peak() -> (usize, usize) {
    let top = (&raw const _stack_start) as usize;
    let bottom = (&raw const _stack_end) as usize;
    let sp = cortex_m::register::msp::read() as usize;
    let mut addr = bottom;
    // Bound: the words from the stack's end to the current stack pointer.
    while addr < sp {
        // SAFETY: `addr` is word-aligned (both linker symbols are) and lies in the stack
        // region below the current stack pointer: RAM that belongs to no live object, which
        // only the paint (or an earlier, deeper call) has written.
        let word = unsafe { core::ptr::read_volatile(addr as *const u32) };
        if word != PAINT {
            break;
        }
        addr = addr.saturating_add(4);
    }
    (top.saturating_sub(addr), top.saturating_sub(bottom))
}

/// CPACR (0xE000_ED88): CP10 and CP11 full access (bits 20–23) means the FPU is on.
fn cpacr() -> u32 {
    // SAFETY: CPACR is a System Control Block register, always mapped on a Cortex-M4; reading
    // it has no side effect.
    unsafe { core::ptr::read_volatile(0xE000_ED88 as *const u32) }
}

fn run(out: &mut Semihosting, memory: &mut ScenarioMemory) -> bool {
    Line::new().str("contextslam-m4f scenario").emit(out);
    let access = cpacr();
    let fpu_on = (access >> 20) & 0xf == 0xf;
    Line::new()
        .str("fpu cpacr")
        .hex32(access)
        .word(if fpu_on { "on" } else { "off" })
        .emit(out);
    Line::new()
        .str("memory scenario_static_bytes")
        .dec(MEMORY_BYTES as u64)
        .word("stack_buffer_bytes")
        .dec(STACK_BUFFER_BYTES as u64)
        .emit(out);
    timer::start();
    let (cal_insns, cal_ticks) = calibrate();
    let overhead = meter_overhead();
    Line::new()
        .str("calibration loop_insns")
        .dec(cal_insns)
        .word("ticks")
        .dec(cal_ticks)
        .word("meter_overhead_ticks")
        .dec(overhead.into())
        .emit(out);
    let mut meter = TimerMeter {
        started: 0,
        ticks: [0; READINGS],
        count: 0,
    };
    let report = match contextslam_scenario::run(memory, &mut meter) {
        Ok(r) => r,
        Err(_) => {
            Line::new().str("error scenario failed").emit(out);
            return false;
        }
    };
    let (peak, painted) = stack_peak();
    report.render(out);
    let to_insns = |ticks: u32| -> u64 {
        u64::from(ticks.saturating_sub(overhead))
            .saturating_mul(cal_insns)
            .checked_div(cal_ticks)
            .unwrap_or(0)
    };
    let (mut min, mut max, mut sum) = (u64::MAX, 0u64, 0u64);
    let measured = meter.ticks.get(..meter.count).unwrap_or(&[]);
    for (i, &t) in measured.iter().enumerate() {
        let insns = to_insns(t);
        min = min.min(insns);
        max = max.max(insns);
        sum = sum.saturating_add(insns);
        Line::new()
            .str("update")
            .dec(i.saturating_add(1) as u64)
            .word("ticks")
            .dec(t.into())
            .word("insns")
            .dec(insns)
            .emit(out);
    }
    let n = measured.len() as u64;
    Line::new()
        .str("insns_per_update updates")
        .dec(n)
        .word("min")
        .dec(if n == 0 { 0 } else { min })
        .word("mean")
        .dec(sum.checked_div(n).unwrap_or(0))
        .word("max")
        .dec(max)
        .emit(out);
    Line::new()
        .str("stack peak_bytes")
        .dec(peak as u64)
        .word("painted_bytes")
        .dec(painted as u64)
        .emit(out);
    let ok = fpu_on
        && cal_ticks > 0
        && n == u64::from(report.filter.updates)
        && peak < painted
        && report.filter.invalid_after_update == 0
        && report.missions.iter().all(|m| m.violations == 0)
        && report.gate.violations == 0;
    Line::new()
        .str(if ok { "done ok" } else { "done FAILED" })
        .emit(out);
    ok
}

#[entry]
fn main() -> ! {
    // The map tiles and tables, in `.bss`: cortex-m-rt hands a `static mut` declared here to
    // `main` as a `&'static mut`, safely, because `main` runs once.
    static mut MEMORY: ScenarioMemory = ScenarioMemory::new();
    let ok = run(&mut Semihosting, MEMORY);
    debug::exit(if ok { EXIT_SUCCESS } else { EXIT_FAILURE });
    halt()
}

/// Where the program stays if the host did not end it.
fn halt() -> ! {
    loop {
        cortex_m::asm::wfi();
    }
}

#[exception]
unsafe fn HardFault(_frame: &ExceptionFrame) -> ! {
    Line::new().str("error hard fault").emit(&mut Semihosting);
    debug::exit(EXIT_FAILURE);
    halt()
}

#[panic_handler]
fn on_panic(_info: &PanicInfo) -> ! {
    // Unreachable in a correct build: scripts/firmware-check fails when this handler, or any
    // core::panicking function, is left in the ELF.
    Line::new().str("error panic").emit(&mut Semihosting);
    debug::exit(EXIT_FAILURE);
    halt()
}
