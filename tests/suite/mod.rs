mod cli;
mod common;
mod config;
mod readers;
mod synth;
