//! Structure-aware fuzzing of every cmflow reader of outside data, on stable Rust.
//!
//! [`targets`] lists the readers and their seed files, [`mutate`] turns `(reader, seed, index)`
//! into one input deterministically, [`runner`] calls the reader on each input inside
//! `catch_unwind` with a watchdog and an allocation check. The `cmflow-fuzz` binary runs it
//! (`cargo run --release -p cmflow-fuzz -- --inputs N`); see its README.

pub mod alloc;
pub mod mutate;
pub mod runner;
pub mod targets;

pub use runner::{Failure, FailureKind, RunOptions, Stats, run, table};
pub use targets::{NAMES, SeedBank, Target, build, check_seeds};
