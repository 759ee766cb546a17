//! Integration tests, one binary (ripgrep style): fixtures are built in code
//! or copied real sample files under `tests/data` (never `../shared`).

mod suite;
