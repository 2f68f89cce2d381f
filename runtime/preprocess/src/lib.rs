//! Camera frame preprocessing for bevloc: crop and area-average resize of RGB8 frames.
//!
//! The runtime and the dataset writer both call [`Resizer::run`], so the model trains on exactly
//! the pixels it later sees. The arithmetic is integer-only (exact area averages, rounded half
//! up), so every target produces the same bytes. The crate is `no_std`: [`Resizer::new`] builds
//! its tables with `alloc`, [`Resizer::run`] allocates nothing and does no I/O.

#![no_std]

extern crate alloc;

pub mod error;
pub mod resize;
pub mod spec;

pub use error::PreprocessError;
pub use resize::Resizer;
pub use spec::PreprocessSpec;
