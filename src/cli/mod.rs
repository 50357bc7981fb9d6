//! The command line: one file a command that needs more than a few lines; `main.rs` holds the
//! parser, the small commands and the exit codes.
pub mod bench;
pub mod bounds;
pub mod calibrate;
pub mod campaign;
pub mod executor;
pub mod run;
pub mod tradeoff;
pub mod transfer;
pub mod validate;
