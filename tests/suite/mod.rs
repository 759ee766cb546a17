mod cli;
mod common;
mod config;
mod fusion;
mod readers;
mod synth;
