//! The harnesses' only source of nondeterminism, so that one body serves two checkers.
//!
//! | call | under `cargo kani` (`cfg(kani)`) | under `cargo test` (the shim) |
//! | --- | --- | --- |
//! | [`any`] | `kani::any()`: every value of the type | exhaustive: the whole domain of a small type (`bool`, 8- and 16-bit integers), refused for larger ones; sampled: edge-biased draws |
//! | [`any_in`] | `kani::any()` + `kani::assume(range)` | exhaustive: every value of the range; sampled: the ends and uniform draws |
//! | [`any_of`] | a symbolic index into the slice | exhaustive: every element; sampled: uniform |
//! | [`any_f32_in`] | `kani::any()` + `kani::assume(lo ≤ v ≤ hi)` | sampled: ends, zero, uniform; refused when exhaustive |
//! | [`assume`] | `kani::assume` | the run is abandoned and counted as rejected |
//! | [`cover!`](crate::cover) | `kani::cover!` | records whether the condition was ever true; the test fails if it never was |
//!
//! The exhaustive driver enumerates every sequence of bounded choices a body makes (an odometer
//! over the choice sequence), so a body that only uses bounded choices is *proved* for its
//! stated finite domain; the sampled driver is a test, not a proof. See [`driver`].

#[cfg(not(kani))]
pub mod driver;

#[cfg(not(kani))]
use core::ops::Bound;
use core::ops::RangeBounds;

/// Integer types a harness may choose from a range.
#[cfg(kani)]
pub trait BoundedInt: Copy + PartialOrd + kani::Arbitrary {
    /// The value as an `i128` (exact for every implementor).
    fn to_i128(self) -> i128;
    /// The value of `v` (which the caller keeps within the type's range).
    fn from_i128(v: i128) -> Self;
    /// Smallest value.
    const LOWEST: Self;
    /// Largest value.
    const HIGHEST: Self;
}

/// Integer types a harness may choose from a range.
#[cfg(not(kani))]
pub trait BoundedInt: Copy + PartialOrd + core::fmt::Debug {
    /// The value as an `i128` (exact for every implementor).
    fn to_i128(self) -> i128;
    /// The value of `v` (which the caller keeps within the type's range).
    fn from_i128(v: i128) -> Self;
    /// Smallest value.
    const LOWEST: Self;
    /// Largest value.
    const HIGHEST: Self;
}

macro_rules! bounded_int {
    ($($t:ty),*) => {$(
        impl BoundedInt for $t {
            fn to_i128(self) -> i128 {
                self as i128
            }
            fn from_i128(v: i128) -> Self {
                // The drivers only produce values inside the (type-checked) range.
                v as $t
            }
            const LOWEST: Self = <$t>::MIN;
            const HIGHEST: Self = <$t>::MAX;
        }
    )*};
}
bounded_int!(u8, u16, u32, u64, usize, i8, i16, i32, i64);

/// Inclusive integer bounds of a range; `None` when it is empty.
#[cfg(not(kani))]
fn inclusive_bounds<T: BoundedInt, R: RangeBounds<T>>(r: &R) -> Option<(i128, i128)> {
    let lo = match r.start_bound() {
        Bound::Included(v) => v.to_i128(),
        Bound::Excluded(v) => v.to_i128().checked_add(1)?,
        Bound::Unbounded => T::LOWEST.to_i128(),
    };
    let hi = match r.end_bound() {
        Bound::Included(v) => v.to_i128(),
        Bound::Excluded(v) => v.to_i128().checked_sub(1)?,
        Bound::Unbounded => T::HIGHEST.to_i128(),
    };
    (lo <= hi).then_some((lo, hi))
}

/// Any value of `T` (see the module table for what each checker makes of it).
#[cfg(kani)]
#[inline(always)]
pub fn any<T: kani::Arbitrary>() -> T {
    kani::any()
}

/// Any value of `T` (see the module table for what each checker makes of it).
#[cfg(not(kani))]
pub fn any<T: driver::Arbitrary>() -> T {
    driver::any::<T>()
}

/// Any integer of the range. An empty range admits no execution (it acts as `assume(false)`).
#[cfg(kani)]
#[inline(always)]
pub fn any_in<T: BoundedInt, R: RangeBounds<T>>(r: R) -> T {
    let v: T = kani::any();
    kani::assume(r.contains(&v));
    v
}

/// Any integer of the range. An empty range admits no execution (it acts as `assume(false)`).
#[cfg(not(kani))]
pub fn any_in<T: BoundedInt, R: RangeBounds<T>>(r: R) -> T {
    match inclusive_bounds(&r) {
        Some((lo, hi)) => {
            let v = T::from_i128(driver::int_in(lo, hi));
            driver::note(&v);
            v
        }
        None => driver::reject(),
    }
}

/// Any element of `items`. An empty slice admits no execution.
#[cfg(kani)]
#[inline(always)]
pub fn any_of<T: Copy>(items: &[T]) -> T {
    let i: usize = kani::any();
    kani::assume(i < items.len());
    items[i]
}

/// Any element of `items`. An empty slice admits no execution.
#[cfg(not(kani))]
pub fn any_of<T: Copy + core::fmt::Debug>(items: &[T]) -> T {
    match items.get(driver::index_below(items.len())) {
        Some(v) => {
            driver::note(v);
            *v
        }
        None => driver::reject(),
    }
}

/// Any `f32` with `lo ≤ v ≤ hi` (so never NaN). Not available to an exhaustive body: the
/// domain is far too large to enumerate.
#[cfg(kani)]
#[inline(always)]
pub fn any_f32_in(lo: f32, hi: f32) -> f32 {
    let v: f32 = kani::any();
    kani::assume(v >= lo && v <= hi);
    v
}

/// Any `f32` with `lo ≤ v ≤ hi` (so never NaN). Not available to an exhaustive body: the
/// domain is far too large to enumerate.
#[cfg(not(kani))]
pub fn any_f32_in(lo: f32, hi: f32) -> f32 {
    driver::f32_in(lo, hi)
}

/// Restricts the checked executions to those where `cond` holds.
#[cfg(kani)]
#[inline(always)]
pub fn assume(cond: bool) {
    kani::assume(cond);
}

/// Restricts the checked executions to those where `cond` holds: a run reaching
/// `assume(false)` is abandoned (and counted as rejected).
#[cfg(not(kani))]
pub fn assume(cond: bool) {
    if !cond {
        driver::reject();
    }
}

/// A cover point: the check fails unless `cond` is true in at least one checked execution, so a
/// harness whose domain misses the case it is about cannot pass vacuously.
#[cfg(kani)]
#[macro_export]
macro_rules! cover {
    ($cond:expr, $msg:literal) => {
        kani::cover!($cond, $msg)
    };
}

/// A cover point: the check fails unless `cond` is true in at least one checked execution, so a
/// harness whose domain misses the case it is about cannot pass vacuously.
#[cfg(not(kani))]
#[macro_export]
macro_rules! cover {
    ($cond:expr, $msg:literal) => {
        $crate::shim::driver::cover_point($cond, $msg, file!(), line!())
    };
}
