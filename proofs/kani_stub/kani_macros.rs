//! The attributes of the `kani` stand-in (`kani.rs`): they leave the item as it is.

extern crate proc_macro;
use proc_macro::TokenStream;

/// `#[kani::proof]`: marks a harness (under Kani).
#[proc_macro_attribute]
pub fn proof(_attr: TokenStream, item: TokenStream) -> TokenStream {
    item
}

/// `#[kani::unwind(n)]`: the loop bound of a harness (under Kani).
#[proc_macro_attribute]
pub fn unwind(_attr: TokenStream, item: TokenStream) -> TokenStream {
    item
}
