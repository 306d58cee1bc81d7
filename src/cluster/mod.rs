//! Running the batch commands on many workers: worker threads × processes × hosts, on timely-dataflow.
//!
//! The model is SPMD: every worker runs the whole command with the same inputs, and the heavy loops
//! (segmenting recordings, GED distances to the prototypes, all-pairs alignments) go through
//! [`map_indexed`]. Outside a cluster (one process, one worker) `map_indexed` is the plain rayon map the
//! code always used, so a single worker is today's code path exactly. Inside a cluster, worker `w` of `P`
//! computes the items `i` with `i % P == w` (deterministic, by index), and one timely exchange hands every
//! worker every result, in index order. Whatever follows (deduplication into isomorphism classes, PCA,
//! k-means, the matrices) is then computed from identical data by identical code on every worker, so the
//! result is byte-identical to the single-process one whatever the shape; only the root worker (process
//! 0, worker 0) writes files ([`is_root`]).
//!
//! This module owns the cluster's shape ([`Shape`], [`ClusterArgs`]), connecting the processes with a
//! deadline and a handshake ([`net`]), the timely worker loop and the exchange ([`run`], [`map_indexed`]),
//! and what crossed the network ([`Traffic`]). It knows nothing about meshes or codebooks: the batch jobs
//! call [`map_indexed`] where they used to call rayon.

pub mod live;
pub mod net;
pub mod streams;

use std::cell::{Cell, RefCell};
use std::path::PathBuf;
use std::rc::Rc;
use std::time::Duration;

use rayon::prelude::*;
use serde::Serialize;
use serde::de::DeserializeOwned;
use timely::communication::allocator::zero_copy::initialize::initialize_networking_from_sockets;
use timely::communication::allocator::{AllocatorBuilder, ProcessBuilder};
use timely::dataflow::operators::{Exchange, Input, Inspect, Probe};
use timely::dataflow::{InputHandle, ProbeHandle};
use timely::worker::Worker;

/// Why a cluster could not run.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ClusterError {
    /// The shape's numbers do not fit together.
    #[error("cluster: {0}")]
    Shape(String),
    /// The host file cannot be read or has the wrong number of lines.
    #[error("cluster host file {path}: {reason}")]
    HostFile {
        /// File.
        path: String,
        /// Why.
        reason: String,
    },
    /// This process cannot listen on its own address.
    #[error(
        "cluster: process {process} cannot listen on {address}: {reason} (is another process using the port? \
         each process needs its own line of the host file)"
    )]
    Bind {
        /// This process.
        process: usize,
        /// Its address.
        address: String,
        /// OS error.
        reason: String,
    },
    /// A peer did not connect, or could not be reached, before the deadline.
    #[error(
        "cluster: process {process} could not reach process {peer} at {address} within {seconds} s ({reason}); \
         start every process of the cluster with the same --processes and host file, or raise --connect-timeout"
    )]
    Unreachable {
        /// This process.
        process: usize,
        /// The missing peer.
        peer: usize,
        /// Its address.
        address: String,
        /// The deadline.
        seconds: f64,
        /// The last error seen.
        reason: String,
    },
    /// A peer answered with another shape or another job.
    #[error("cluster: the process at {address} {what}; start every process with the same arguments")]
    Mismatch {
        /// The peer's address.
        address: String,
        /// What differs.
        what: String,
    },
    /// timely could not start its workers.
    #[error("cluster: timely-dataflow could not start: {0}")]
    Timely(String),
    /// A worker failed (panicked); its message.
    #[error("cluster: worker {worker} failed: {message}")]
    Worker {
        /// Global worker index.
        worker: usize,
        /// The panic message.
        message: String,
    },
    /// An item computed by another worker failed there; its message.
    #[error("{0}")]
    Remote(String),
    /// A peer process went away (its connection closed or failed) after the cluster had connected.
    #[error(
        "cluster: lost a peer process ({0}); this process stops too. Start every process again with the same \
         command: live streams resume from their checkpoints"
    )]
    PeerLost(String),
}

/// Set by the panic hook of [`watch_for_lost_peers`] when timely's networking fails.
static PEER_LOST: std::sync::OnceLock<String> = std::sync::OnceLock::new();

/// Why a peer process was lost, once timely's networking has failed in this process.
pub fn peer_lost() -> Option<String> {
    PEER_LOST.get().cloned()
}

/// timely's network threads panic when a peer's connection closes or fails ("timely communication error:
/// ..."), and its workers would then wait for that peer for ever. This hook (installed once, in front of
/// the previous one) records such a panic instead of printing it, and the worker loops see it
/// ([`peer_lost`]) and stop with [`ClusterError::PeerLost`]. Other panics go to the previous hook, until a
/// peer is lost: the panics that follow are its consequences and are not printed either.
fn watch_for_lost_peers() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        let previous = std::panic::take_hook();
        std::panic::set_hook(Box::new(move |info| {
            let payload = info.payload();
            let message = payload
                .downcast_ref::<String>()
                .map(String::as_str)
                .or_else(|| payload.downcast_ref::<&str>().copied())
                .unwrap_or("");
            if message.contains("timely communication error") {
                let _ = PEER_LOST.set(message.to_string());
                tracing::debug!("cluster: {message}");
                return;
            }
            // Once a peer is lost, the panics that follow (timely's queues, the streams waiting for answers)
            // are its consequences: the run stops with `PeerLost`, which says it once.
            if PEER_LOST.get().is_some() {
                tracing::debug!("after a lost peer: {message}");
                return;
            }
            previous(info)
        }));
    });
}

/// The standard timely arguments, as long flags (`-h` is clap's help, so timely's short `-w -n -p -h` are
/// not used).
#[derive(Debug, Clone, Default, clap::Args)]
pub struct ClusterArgs {
    /// Worker threads in this process (timely's -w). One process with one worker is the plain,
    /// non-distributed run.
    #[arg(long, value_name = "N", default_value_t = 1, help_heading = "Cluster (docs/scaling.md)")]
    pub workers: usize,
    /// Number of processes in the cluster (timely's -n).
    #[arg(long, value_name = "N", default_value_t = 1, help_heading = "Cluster (docs/scaling.md)")]
    pub processes: usize,
    /// This process's index, 0 to processes - 1 (timely's -p); process 0 writes the outputs.
    #[arg(long, value_name = "I", default_value_t = 0, help_heading = "Cluster (docs/scaling.md)")]
    pub process: usize,
    /// A file with one `host:port` per process, in process order (timely's -h). Without it processes
    /// listen on 127.0.0.1:2101, :2102, ...
    #[arg(long, value_name = "FILE", help_heading = "Cluster (docs/scaling.md)")]
    pub hostfile: Option<PathBuf>,
    /// Seconds to wait for every peer process before failing.
    #[arg(long, value_name = "SECONDS", default_value_t = 30.0, help_heading = "Cluster (docs/scaling.md)")]
    pub connect_timeout: f64,
}

/// Where this process stands in the cluster.
#[derive(Debug, Clone, PartialEq)]
pub struct Shape {
    /// Worker threads per process.
    pub workers: usize,
    /// Processes.
    pub processes: usize,
    /// This process.
    pub process: usize,
    /// Every process's address, in process order.
    pub hosts: Vec<String>,
    /// How long to wait for the peers.
    pub connect_timeout: Duration,
    /// A digest of the job (command and arguments); peers with another digest are refused.
    pub job: u64,
}

/// The first port of the default addresses (timely's convention).
pub const DEFAULT_PORT: u16 = 2101;

impl Shape {
    /// One process with one worker: the plain run.
    pub fn single() -> Self {
        Shape {
            workers: 1,
            processes: 1,
            process: 0,
            hosts: Vec::new(),
            connect_timeout: Duration::from_secs(30),
            job: 0,
        }
    }

    /// Total workers in the cluster.
    pub fn peers(&self) -> usize {
        self.workers * self.processes
    }

    /// Whether this is the plain, non-distributed run.
    pub fn is_single(&self) -> bool {
        self.peers() == 1
    }
}

impl ClusterArgs {
    /// The shape these flags describe, for a job whose arguments digest to `job`.
    pub fn shape(&self, job: u64) -> Result<Shape, ClusterError> {
        if self.workers == 0 {
            return Err(ClusterError::Shape("--workers must be at least 1".into()));
        }
        if self.processes == 0 {
            return Err(ClusterError::Shape("--processes must be at least 1".into()));
        }
        if self.process >= self.processes {
            return Err(ClusterError::Shape(format!(
                "--process {} is not below --processes {} (processes are numbered from 0)",
                self.process, self.processes
            )));
        }
        if !(self.connect_timeout.is_finite() && self.connect_timeout > 0.0) {
            return Err(ClusterError::Shape(format!("--connect-timeout {} must be positive", self.connect_timeout)));
        }
        let hosts = match &self.hostfile {
            Some(path) => {
                let text = crate::io::read_regular_file(path)
                    .map_err(|e| ClusterError::HostFile { path: path.display().to_string(), reason: e.to_string() })?;
                let text = String::from_utf8_lossy(&text);
                let hosts: Vec<String> = text
                    .lines()
                    .map(str::trim)
                    .filter(|l| !l.is_empty() && !l.starts_with('#'))
                    .map(String::from)
                    .collect();
                if hosts.len() < self.processes {
                    return Err(ClusterError::HostFile {
                        path: path.display().to_string(),
                        reason: format!(
                            "{} addresses for {} processes (one host:port a line)",
                            hosts.len(),
                            self.processes
                        ),
                    });
                }
                hosts
            }
            None => (0..self.processes).map(|i| format!("127.0.0.1:{}", DEFAULT_PORT as usize + i)).collect(),
        };
        Ok(Shape {
            workers: self.workers,
            processes: self.processes,
            process: self.process,
            hosts,
            connect_timeout: Duration::from_secs_f64(self.connect_timeout),
            job,
        })
    }
}

/// A digest of a command line with the flags that legitimately differ between processes (`--process`)
/// left out: peers compare it in the handshake.
pub fn job_digest(args: &[String]) -> u64 {
    let mut h = crate::rng::SplitMix64::new(0x5eed_c105);
    let mut skip = false;
    for a in args {
        if skip {
            skip = false;
            continue;
        }
        if a == "--process" {
            skip = true;
            continue;
        }
        if a.starts_with("--process=") {
            continue;
        }
        for b in a.bytes().chain(std::iter::once(0)) {
            h = crate::rng::SplitMix64::new(h.next_u64() ^ u64::from(b));
        }
    }
    h.next_u64()
}

/// What one worker sent to the others.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Traffic {
    /// Global worker index.
    pub worker: usize,
    /// Exchanges (rounds of [`map_indexed`]).
    pub exchanges: u64,
    /// Payload bytes sent to other workers (any process).
    pub bytes_to_workers: u64,
    /// Of those, bytes sent to workers of other processes (over TCP).
    pub bytes_to_processes: u64,
}

/// One record of the exchange: (destination worker, round, source worker, payload).
type Record = (u64, u64, u32, Vec<u8>);

/// The state of one worker's exchange, held in a thread local while the job runs.
struct Exchanger {
    worker: Worker,
    input: InputHandle<u64, timely::container::CapacityContainerBuilder<Vec<Record>>>,
    probe: ProbeHandle<u64>,
    inbox: Rc<RefCell<Vec<Record>>>,
    round: u64,
    workers_per_process: usize,
    traffic: Traffic,
}

impl Exchanger {
    fn new(worker: &mut Worker, workers_per_process: usize) -> Self {
        let inbox: Rc<RefCell<Vec<Record>>> = Rc::default();
        let sink = Rc::clone(&inbox);
        let probe = ProbeHandle::new();
        let input = worker.dataflow::<u64, _, _>(|scope| {
            let (input, stream) = scope.new_input::<Vec<Record>>();
            stream
                .exchange(|r: &Record| r.0)
                .inspect(move |r: &Record| sink.borrow_mut().push(r.clone()))
                .probe_with(&probe);
            input
        });
        let traffic = Traffic { worker: worker.index(), ..Traffic::default() };
        Exchanger { worker: worker.clone(), input, probe, inbox, round: 0, workers_per_process, traffic }
    }

    /// Every worker's `payload` of this round, in worker order (a collective: every worker calls it).
    fn all_gather(&mut self, payload: Vec<u8>) -> Vec<Vec<u8>> {
        let (me, peers) = (self.worker.index(), self.worker.peers());
        let round = self.round;
        for dest in 0..peers {
            if dest != me {
                self.traffic.bytes_to_workers += payload.len() as u64;
                if dest / self.workers_per_process != me / self.workers_per_process {
                    self.traffic.bytes_to_processes += payload.len() as u64;
                }
            }
            self.input.send((dest as u64, round, me as u32, payload.clone()));
        }
        self.round += 1;
        self.traffic.exchanges += 1;
        self.input.advance_to(self.round);
        // Park between steps (woken by arriving data, at most 1 ms): a spinning worker would take the
        // core of the one still computing.
        while self.probe.less_than(self.input.time()) {
            stop_if_a_peer_is_lost();
            self.worker.step_or_park(Some(Duration::from_millis(1)));
        }
        // Faster workers may already have sent the next round's records: keep those.
        let mut inbox = self.inbox.borrow_mut();
        let (mut mine, later): (Vec<Record>, Vec<Record>) = inbox.drain(..).partition(|r| r.1 == round);
        *inbox = later;
        mine.sort_by_key(|r| r.2);
        debug_assert_eq!(mine.len(), peers, "one record per worker and round");
        mine.into_iter().map(|r| r.3).collect()
    }
}

/// A lost peer will never answer: this worker stops (its thread ends; [`join_workers`] reports why).
fn stop_if_a_peer_is_lost() {
    if let Some(message) = peer_lost() {
        panic!("cluster: {message}");
    }
}

thread_local! {
    static EXCHANGER: RefCell<Option<Exchanger>> = const { RefCell::new(None) };
    static PEER: Cell<(usize, usize)> = const { Cell::new((0, 1)) };
}

/// This worker's global index and the number of workers (`(0, 1)` outside a cluster).
pub fn peer() -> (usize, usize) {
    PEER.with(Cell::get)
}

/// Whether this worker writes the outputs: always outside a cluster, worker 0 of process 0 inside.
pub fn is_root() -> bool {
    peer().0 == 0
}

/// `f(0), …, f(n - 1)`, in index order, on every worker.
///
/// Outside a cluster (and inside a call of itself) this is a rayon map. Inside a cluster each worker
/// computes its own indices (`i % workers == worker`) one after the other, and one exchange gives every
/// worker all of them. Every worker of a cluster must make the same calls in the same order (they do, as
/// they run the same job on the same data). The values cross the network as JSON (`f64` round-trips
/// exactly), so `R` must not hold NaN or infinite floats.
pub fn map_indexed<R, F>(n: usize, f: F) -> Vec<R>
where
    R: Serialize + DeserializeOwned + Send,
    F: Fn(usize) -> R + Sync + Send,
{
    let Some(mut ex) = EXCHANGER.with(|e| e.borrow_mut().take()) else {
        return (0..n).into_par_iter().map(&f).collect();
    };
    let (me, peers) = (ex.worker.index(), ex.worker.peers());
    let mine: Vec<(usize, R)> = (me..n).step_by(peers).map(|i| (i, f(i))).collect();
    let payload = serde_json::to_vec(&mine).expect("cluster values serialise to JSON");
    drop(mine);
    let gathered = ex.all_gather(payload);
    EXCHANGER.with(|e| *e.borrow_mut() = Some(ex));
    let mut slots: Vec<Option<R>> = (0..n).map(|_| None).collect();
    for (from, bytes) in gathered.iter().enumerate() {
        let items: Vec<(usize, R)> = serde_json::from_slice(bytes).unwrap_or_else(|e| {
            panic!("cluster: worker {from}'s results do not decode ({e}); a NaN or infinite value cannot cross")
        });
        for (i, r) in items {
            slots[i] = Some(r);
        }
    }
    slots
        .into_iter()
        .enumerate()
        .map(|(i, r)| r.unwrap_or_else(|| panic!("cluster: no worker computed item {i}")))
        .collect()
}

/// As [`map_indexed`] over fallible items: another worker's error arrives as its message, turned into `E`
/// by `From<ClusterError>` ([`ClusterError::Remote`], which displays as the message itself).
pub fn map_results<T, E, F>(n: usize, f: F) -> Vec<Result<T, E>>
where
    T: Serialize + DeserializeOwned + Send,
    E: std::fmt::Display + Send + From<ClusterError>,
    F: Fn(usize) -> Result<T, E> + Sync + Send,
{
    if EXCHANGER.with(|e| e.borrow().is_none()) {
        return (0..n).into_par_iter().map(&f).collect();
    }
    // Each worker keeps its own errors as they are; the others get their messages.
    let own: std::sync::Mutex<Vec<(usize, E)>> = std::sync::Mutex::new(Vec::new());
    let wire: Vec<Result<T, String>> = map_indexed(n, |i| {
        f(i).map_err(|e| {
            let message = e.to_string();
            own.lock().expect("not poisoned").push((i, e));
            message
        })
    });
    let mut own = own.into_inner().expect("not poisoned");
    wire.into_iter()
        .enumerate()
        .map(|(i, r)| {
            r.map_err(|message| match own.iter().position(|(j, _)| *j == i) {
                Some(k) => own.swap_remove(k).1,
                None => E::from(ClusterError::Remote(message)),
            })
        })
        .collect()
}

/// Starts this process's timely workers for `shape`, each running `job`; connects to the peer processes
/// first (with the shape's deadline and handshake) when there are several.
pub(crate) fn start_workers<T, F>(shape: &Shape, job: F) -> Result<timely::communication::WorkerGuards<T>, ClusterError>
where
    T: Send + 'static,
    F: Fn(&mut Worker) -> T + Send + Sync + 'static,
{
    watch_for_lost_peers();
    let (builders, guard): (Vec<AllocatorBuilder>, Box<dyn std::any::Any + Send>) = if shape.processes == 1 {
        timely::CommunicationConfig::Process(shape.workers).try_build().map_err(ClusterError::Timely)?
    } else {
        let sockets = net::connect(shape)?;
        let hooks = timely::communication::Hooks::default();
        let local = ProcessBuilder::new_typed_vector(shape.workers, hooks.refill.clone(), hooks.spill.clone());
        let (tcp, guard) = initialize_networking_from_sockets(local, sockets, shape.process, shape.workers, hooks)
            .map_err(|e| ClusterError::Timely(e.to_string()))?;
        (tcp.into_iter().map(AllocatorBuilder::Tcp).collect(), Box::new(guard))
    };
    timely::execute::execute_from(builders, guard, timely::WorkerConfig::default(), job).map_err(ClusterError::Timely)
}

/// Waits for every worker of `guards` and returns their results, or [`ClusterError::PeerLost`] when a peer
/// process was lost: then timely's network threads have failed, and joining them would fail again, so the
/// guards are left behind (the process is about to stop with that error).
pub(crate) fn join_workers<T: Send + 'static>(
    guards: timely::communication::WorkerGuards<T>,
) -> Result<Vec<Result<T, String>>, ClusterError> {
    while !guards.guards().iter().all(std::thread::JoinHandle::is_finished) {
        std::thread::sleep(Duration::from_millis(5));
    }
    if let Some(message) = peer_lost() {
        std::mem::forget(guards);
        return Err(ClusterError::PeerLost(message));
    }
    Ok(guards.join())
}

/// Runs `job` on every worker of this process of the cluster `shape` and returns each local worker's
/// result with its traffic, in local worker order (process 0's first is the root's). A single shape calls
/// `job` on this thread, without timely.
pub fn run<T, F>(shape: &Shape, job: F) -> Result<Vec<(T, Traffic)>, ClusterError>
where
    T: Send + 'static,
    F: Fn() -> T + Send + Sync + 'static,
{
    if shape.is_single() {
        return Ok(vec![(job(), Traffic::default())]);
    }
    let workers_per_process = shape.workers;
    let guards = start_workers(shape, move |worker| {
        let ex = Exchanger::new(worker, workers_per_process);
        PEER.with(|p| p.set((worker.index(), worker.peers())));
        EXCHANGER.with(|e| *e.borrow_mut() = Some(ex));
        let out = job();
        let mut ex = EXCHANGER.with(|e| e.borrow_mut().take()).expect("the exchanger is back after the job");
        let traffic = ex.traffic;
        drop(ex.input);
        while !ex.probe.done() {
            stop_if_a_peer_is_lost();
            ex.worker.step_or_park(Some(Duration::from_millis(1)));
        }
        PEER.with(|p| p.set((0, 1)));
        (out, traffic)
    })?;
    let first = shape.process * shape.workers;
    join_workers(guards)?
        .into_iter()
        .enumerate()
        .map(|(i, r)| r.map_err(|message| ClusterError::Worker { worker: first + i, message }))
        .collect()
}
