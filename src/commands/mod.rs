//! One module per command (`loci <command> …`): each parses its own flags (clap `Args`),
//! turns them into library calls and reports. The composition they share — flags →
//! configuration → registry → built components — is `flag_config` and the library crates
//! (`loci_registry`, `loci_run`); `experiment` is the Lua/JSON front end of `loci run FILE`.

pub mod calibrate;
pub mod compare;
pub mod demo;
pub mod experiment;
pub mod export;
pub mod extract;
pub mod fit_sigma;
pub mod imagery;
pub mod label;
pub mod map;
pub mod matcher;
pub mod paths;
pub mod plot;
pub mod plugin;
pub mod run;
pub mod serve;
pub mod simulate;
pub mod sweep;
pub mod wag;
