//! Reporting for estimatord: the error tables and the PNG plots.
//!
//! It reproduces the paper's Section IV in-process (design, closed-loop run, the four
//! estimators on the same measurements), and draws the paper's figures with plotters. It sits
//! beside the product: nothing in the daemon or the simulator depends on it.

pub mod evaluation;
pub mod montecarlo;
pub mod plot;
pub mod reproduction;
pub mod stats;
