//! Integration tests: one binary, one module per concern.

mod adjust;
mod adjust_drift;
mod adjust_gpu;
mod calibrate;
mod cli;
mod closed_form;
mod common;
mod crs;
mod csd;
mod delivered;
mod delivered_block;
mod examples;
mod gpu_cpu;
mod hostile;
mod hostile_config;
mod interrupt;
mod moments_gpu;
mod monte_carlo;
mod overwrite;
mod planes;
mod readers;
mod report;
mod simulate;
mod units;
mod verify;
