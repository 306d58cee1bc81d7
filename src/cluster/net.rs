//! Connecting the processes of a cluster: one TCP stream per pair, with a deadline and a handshake.
//!
//! timely's own connection code retries forever (and prints to stdout); this one gives up with
//! [`ClusterError::Unreachable`] when a peer has not answered within the shape's `connect_timeout`, and
//! refuses a peer that runs another shape or another job ([`ClusterError::Mismatch`]). Process `i` listens
//! on its own address, connects to every lower process and accepts every higher one, as timely does, so
//! the streams can be handed to timely's networking unchanged (process `i`'s own slot is `None`).

use std::io::{Read, Write};
use std::net::{TcpListener, TcpStream, ToSocketAddrs};
use std::time::{Duration, Instant};

use super::{ClusterError, Shape};

/// The handshake's first bytes.
const MAGIC: &[u8; 8] = b"SMCLUST1";
/// Handshake length: magic, process, processes, workers, job digest.
const HELLO: usize = 8 + 4 * 8;
/// Pause between connection attempts.
const RETRY: Duration = Duration::from_millis(100);

fn hello(shape: &Shape) -> [u8; HELLO] {
    let mut b = [0u8; HELLO];
    b[..8].copy_from_slice(MAGIC);
    for (k, v) in [shape.process as u64, shape.processes as u64, shape.workers as u64, shape.job].iter().enumerate() {
        b[8 + 8 * k..16 + 8 * k].copy_from_slice(&v.to_be_bytes());
    }
    b
}

/// Reads a peer's hello and checks it against ours; returns the peer's process index.
fn check_hello(stream: &mut TcpStream, shape: &Shape, address: &str) -> Result<usize, String> {
    let mut b = [0u8; HELLO];
    stream.read_exact(&mut b).map_err(|e| format!("no handshake: {e}"))?;
    let mismatch = |what: String| Err(what);
    if &b[..8] != MAGIC {
        return mismatch(format!("{address} is not a strainmatch cluster process (wrong handshake)"));
    }
    let field = |k: usize| u64::from_be_bytes(b[8 + 8 * k..16 + 8 * k].try_into().expect("8 bytes"));
    let (process, processes, workers, job) = (field(0), field(1), field(2), field(3));
    if processes != shape.processes as u64 || workers != shape.workers as u64 {
        return mismatch(format!(
            "runs {processes} processes × {workers} workers, this one {} × {}",
            shape.processes, shape.workers
        ));
    }
    if job != shape.job {
        return mismatch("runs another command or other arguments".into());
    }
    if process >= processes || process == shape.process as u64 {
        return mismatch(format!("claims to be process {process}"));
    }
    Ok(process as usize)
}

fn resolve(address: &str) -> Result<std::net::SocketAddr, String> {
    address
        .to_socket_addrs()
        .map_err(|e| format!("cannot resolve: {e}"))?
        .next()
        .ok_or_else(|| "resolves to no address".to_string())
}

/// One stream per process (`None` at this process's own index), every peer checked, or an error once
/// `shape.connect_timeout` has passed.
pub fn connect(shape: &Shape) -> Result<Vec<Option<TcpStream>>, ClusterError> {
    let (me, n) = (shape.process, shape.processes);
    let start = Instant::now();
    let deadline = start + shape.connect_timeout;
    let seconds = shape.connect_timeout.as_secs_f64();
    let unreachable = |peer: usize, reason: String| ClusterError::Unreachable {
        process: me,
        peer,
        address: shape.hosts[peer].clone(),
        seconds,
        reason,
    };
    let mismatch = |peer: usize, what: String| ClusterError::Mismatch { address: shape.hosts[peer].clone(), what };
    let listener = if me + 1 < n {
        let l = TcpListener::bind(&shape.hosts[me]).map_err(|e| ClusterError::Bind {
            process: me,
            address: shape.hosts[me].clone(),
            reason: e.to_string(),
        })?;
        l.set_nonblocking(true).map_err(|e| ClusterError::Timely(e.to_string()))?;
        Some(l)
    } else {
        None
    };
    let mut sockets: Vec<Option<TcpStream>> = (0..n).map(|_| None).collect();
    let mine = hello(shape);
    for (peer, slot) in sockets.iter_mut().enumerate().take(me) {
        let mut last = String::from("no attempt");
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Err(unreachable(peer, last));
            }
            let attempt = resolve(&shape.hosts[peer]).and_then(|a| {
                TcpStream::connect_timeout(&a, left.min(Duration::from_secs(1))).map_err(|e| e.to_string())
            });
            match attempt {
                Ok(mut s) => {
                    s.set_read_timeout(Some(left.max(Duration::from_millis(10)))).ok();
                    s.write_all(&mine).map_err(|e| unreachable(peer, e.to_string()))?;
                    match check_hello(&mut s, shape, &shape.hosts[peer]) {
                        Ok(p) if p == peer => {}
                        Ok(p) => return Err(mismatch(peer, format!("answers as process {p}, not {peer}"))),
                        Err(what) if what.starts_with("no handshake") => return Err(unreachable(peer, what)),
                        Err(what) => return Err(mismatch(peer, what)),
                    }
                    *slot = Some(s);
                    break;
                }
                Err(e) => {
                    last = e;
                    std::thread::sleep(RETRY.min(deadline.saturating_duration_since(Instant::now())));
                }
            }
        }
    }
    if let Some(listener) = listener {
        while let Some(missing) = (me + 1..n).find(|&p| sockets[p].is_none()) {
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Err(unreachable(missing, "it never connected".into()));
            }
            match listener.accept() {
                Ok((mut s, from)) => {
                    s.set_nonblocking(false).ok();
                    s.set_read_timeout(Some(left.max(Duration::from_millis(10)))).ok();
                    // Ours first, so that a peer of another shape learns why as well.
                    s.write_all(&mine)
                        .map_err(|e| ClusterError::Mismatch { address: from.to_string(), what: e.to_string() })?;
                    let peer = check_hello(&mut s, shape, &from.to_string())
                        .map_err(|what| ClusterError::Mismatch { address: from.to_string(), what })?;
                    if peer < me || sockets[peer].is_some() {
                        return Err(ClusterError::Mismatch {
                            address: from.to_string(),
                            what: format!("claims to be process {peer}, which is already connected or lower"),
                        });
                    }
                    sockets[peer] = Some(s);
                }
                Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {
                    std::thread::sleep(Duration::from_millis(20).min(left));
                }
                Err(e) => return Err(unreachable(missing, e.to_string())),
            }
        }
    }
    for s in sockets.iter_mut().flatten() {
        s.set_read_timeout(None).ok();
        s.set_nodelay(true).ok();
    }
    tracing::info!(process = me, processes = n, "cluster connected in {:.3} s", start.elapsed().as_secs_f64());
    Ok(sockets)
}
