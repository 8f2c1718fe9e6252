//! A stand-in for the `kani` crate, for one purpose only: type-checking the `cfg(kani)` paths
//! of the harnesses where Kani cannot be installed (`scripts/kani-typecheck`), so that they
//! cannot rot unseen. It proves nothing and is never linked into a test: `any()` returns the
//! default value, `assume` and `cover!` do nothing. The real crate comes with Kani.

pub use kani_macros::{proof, unwind};

/// The types the harnesses draw with `kani::any()`.
pub trait Arbitrary {
    /// A value of the type (here: the default; under Kani: every value).
    fn any() -> Self;
}

macro_rules! arbitrary_by_default {
    ($($t:ty),*) => {$(
        impl Arbitrary for $t {
            fn any() -> Self {
                Default::default()
            }
        }
    )*};
}
arbitrary_by_default!(bool, u8, u16, u32, u64, usize, i8, i16, i32, i64, f32, f64);

/// A value of `T` (under Kani: a symbolic one).
pub fn any<T: Arbitrary>() -> T {
    T::any()
}

/// Restricts the values considered (under Kani); does nothing here.
pub fn assume(_cond: bool) {}

/// A branch that must be reachable (under Kani); here it only type-checks its arguments.
#[macro_export]
macro_rules! cover {
    ($cond:expr, $msg:literal) => {
        let _: bool = $cond;
        let _: &str = $msg;
    };
}
