//! The `strainmatch` command line (thin: parses, loads config, runs library code).
fn main() {}
