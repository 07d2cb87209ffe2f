//! no_std guard: see Cargo.toml.
#![no_std]

#[panic_handler]
fn panic(_: &core::panic::PanicInfo<'_>) -> ! {
    loop {}
}

pub use locfuse_core::*;
