mod cli;
mod common;
mod config;
mod descriptor;
mod fusion;
mod readers;
mod registration;
mod synth;
