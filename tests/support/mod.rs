//! Helpers shared by the tests that start clusters of processes (`tests/cluster.rs`,
//! `tests/cluster_live.rs`): free localhost ports, and waiting for a child process with a bound.

use std::net::TcpListener;
use std::process::{Child, Output};
use std::time::{Duration, Instant};

/// `n` localhost ports free right now (bound, then released).
pub fn free_ports(n: usize) -> Vec<u16> {
    let listeners: Vec<TcpListener> = (0..n).map(|_| TcpListener::bind("127.0.0.1:0").unwrap()).collect();
    listeners.iter().map(|l| l.local_addr().unwrap().port()).collect()
}

/// Waits at most `limit` for `child`; kills it and fails the test after that.
pub fn wait_bounded(mut child: Child, limit: Duration) -> Output {
    let start = Instant::now();
    loop {
        if child.try_wait().unwrap().is_some() {
            return child.wait_with_output().unwrap();
        }
        if start.elapsed() > limit {
            child.kill().ok();
            let out = child.wait_with_output().unwrap();
            panic!("process still running after {limit:?}: {}", String::from_utf8_lossy(&out.stderr));
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}
