//! estimatord's integration tests, one binary: the pipeline on bad input, the service loop
//! in-process over in-memory buses, and the `estimatord` binary itself.

mod bad_input;
mod binary;
mod car_dbc;
mod common;
mod data_safety;
mod pipeline;
mod replay_batch;
mod service;
