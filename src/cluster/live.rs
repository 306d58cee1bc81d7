//! Many live streams on the workers of a cluster, with the library's references sharded across them.
//!
//! Each stream runs where its owner worker lives ([`super::streams::owner`]), as one
//! [`crate::runtime::live::run`] with its own sink, `seq` and checkpoint, exactly as it runs alone. Only its
//! per-frame matcher differs: instead of scoring every reference on the stream's thread, it hands each live
//! signature frame to its owner worker ([`ShardClient`], a [`RemoteScores`]), which broadcasts it to every
//! worker's shard of the references (worker `w` of `P` holds references `w, w + P, …`). Each shard updates
//! its alignments for that stream and answers with its best `matching.top`; the owner gathers the `P`
//! partial lists and the stream merges them in [`best_first`] order, which is the library's best `top`
//! exactly, so every event is byte-identical to the single-process run.
//!
//! [`best_first`]: crate::align::frame_match::best_first
//!
//! A checkpoint stays the stream's own and complete: when the stream saves, its client fetches every
//! shard's alignments for that stream ([`RemoteScores::snapshot`]) and the checkpoint holds them in library
//! order, as a single-process checkpoint does; on resume they go back to the shards
//! ([`RemoteScores::restore`]). Every request of one stream is answered before its next one, so what the
//! shards hold is always exactly the stream's position.
//!
//! On timely: one dataflow per worker, `requests → exchange(target shard) → shard operator → exchange(owner)
//! → routed to the stream's reply channel`. Progress tracking is used only to finish (a worker leaves once
//! every worker's streams have ended and every message has been delivered): a stream waits for the answers
//! to its own frame, never for a frontier, so a slow stream does not hold the others back.
//!
//! This module owns the shard service, its wire format and the client; it does not open sources or write
//! logs (the live commands do). A lost peer process ends the run with [`ClusterError::PeerLost`].

use std::cell::RefCell;
use std::collections::HashMap;
use std::rc::Rc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::Thread;
use std::time::Duration;

use crossbeam_channel::{Receiver, Sender, TryRecvError};
use serde::{Deserialize, Serialize};
use timely::dataflow::channels::pact::Exchange as ExchangePact;
use timely::dataflow::operators::generic::operator::Operator;
use timely::dataflow::operators::{Input, Probe};
use timely::dataflow::{InputHandle, ProbeHandle};
use timely::worker::Worker;

use super::{ClusterError, Shape, join_workers, peer_lost, start_workers};
use crate::align::dtw::{LiveSubsequence, SubsequenceMatch};
use crate::align::frame_match::{
    RemoteScores, ShardScorer, SignatureReference, join_shards, keep_best, split_by_shard,
};

/// What the shards need: the library's references and the matcher's settings.
#[derive(Debug, Clone)]
pub struct ShardSpec {
    /// Every reference, in library order (each worker keeps its shard of them).
    pub references: Arc<Vec<SignatureReference>>,
    /// `signature.live_decay`.
    pub decay: f64,
}

/// A request to one shard, about one stream.
#[derive(Debug, Serialize, Deserialize)]
enum Request {
    /// Score live frame number `position` (quantised signature `query`) and answer with the best `best`.
    Score { position: u64, query: Vec<u8>, best: u32 },
    /// Answer with the shard's alignments (after `position` frames).
    Snapshot { position: u64 },
    /// Take these alignments (the shard's, after `position` frames).
    Restore { position: u64, states: Vec<LiveSubsequence> },
}

/// A shard's answer.
#[derive(Debug, Serialize, Deserialize)]
enum Answer {
    /// The shard's best matches, `(global reference index, match)`, in
    /// [`best_first`](crate::align::frame_match::best_first) order.
    Scores(Vec<(u32, SubsequenceMatch)>),
    /// The shard's alignments, in its reference order.
    States(Vec<LiveSubsequence>),
    /// Restored.
    Restored,
    /// The request did not fit the shard's state (a protocol error, never expected).
    Failed(String),
}

/// A request on the wire: (target worker, owner worker, stream, request bytes).
type RequestRecord = (u32, u32, u32, Vec<u8>);
/// An answer on the wire: (owner worker, stream, shard worker, answer bytes).
type AnswerRecord = (u32, u32, u32, Vec<u8>);

/// What a stream's client gives its owner worker.
enum ToWorker {
    /// Route this stream's answers to `answers`.
    Register { stream: u32, answers: Sender<(u32, Answer)> },
    /// Send `request` to every shard (or to one, `Some(target)`).
    Send { stream: u32, target: Option<u32>, request: Vec<u8> },
    /// The per-target requests of a restore: one per shard, in worker order.
    SendEach { stream: u32, requests: Vec<Vec<u8>> },
}

/// One stream's handle on the shards, through its owner worker (a [`RemoteScores`] for its
/// [`crate::align::frame_match::FrameMatcher`]). Every call waits for every shard's answer.
#[derive(Debug)]
pub struct ShardClient {
    stream: u32,
    peers: usize,
    references: usize,
    to_worker: Sender<ToWorker>,
    answers: Receiver<(u32, Answer)>,
    wake: Thread,
}

fn encode<T: Serialize>(value: &T) -> Vec<u8> {
    postcard::to_stdvec(value).expect("cluster messages serialise")
}

impl ShardClient {
    fn send(&self, message: ToWorker) -> Result<(), String> {
        self.to_worker.send(message).map_err(|_| "the owner worker has stopped".to_string())?;
        self.wake.unpark();
        Ok(())
    }

    /// Every shard's answer to the request just sent, in shard order.
    fn gather(&self) -> Result<Vec<Answer>, String> {
        let mut answers: Vec<Option<Answer>> = (0..self.peers).map(|_| None).collect();
        for _ in 0..self.peers {
            let (shard, answer) =
                self.answers.recv().map_err(|_| "the owner worker stopped before every shard answered".to_string())?;
            if let Answer::Failed(message) = answer {
                return Err(format!("shard {shard}: {message}"));
            }
            let slot = answers.get_mut(shard as usize).ok_or_else(|| format!("an answer from shard {shard}"))?;
            if slot.replace(answer).is_some() {
                return Err(format!("two answers from shard {shard}"));
            }
        }
        Ok(answers.into_iter().map(|a| a.expect("one answer per shard")).collect())
    }
}

impl RemoteScores for ShardClient {
    fn score(
        &mut self,
        position: u64,
        query: &[u8],
        best: usize,
        out: &mut Vec<(usize, SubsequenceMatch)>,
    ) -> Result<(), String> {
        let request = encode(&Request::Score { position, query: query.to_vec(), best: best as u32 });
        self.send(ToWorker::Send { stream: self.stream, target: None, request })?;
        out.clear();
        for answer in self.gather()? {
            let Answer::Scores(part) = answer else {
                return Err("a shard answered a score with something else".into());
            };
            out.extend(part.into_iter().map(|(i, m)| (i as usize, m)));
        }
        keep_best(out, 0, best);
        Ok(())
    }

    fn snapshot(&self, position: u64) -> Result<Vec<LiveSubsequence>, String> {
        self.send(ToWorker::Send {
            stream: self.stream,
            target: None,
            request: encode(&Request::Snapshot { position }),
        })?;
        let mut parts = Vec::with_capacity(self.peers);
        for answer in self.gather()? {
            let Answer::States(states) = answer else {
                return Err("a shard answered a snapshot with something else".into());
            };
            parts.push(states);
        }
        join_shards(parts, self.references)
    }

    fn restore(&mut self, position: u64, states: Vec<LiveSubsequence>) -> Result<(), String> {
        let parts = split_by_shard(states, self.peers);
        let requests = parts.into_iter().map(|states| encode(&Request::Restore { position, states })).collect();
        self.send(ToWorker::SendEach { stream: self.stream, requests })?;
        for answer in self.gather()? {
            if !matches!(answer, Answer::Restored) {
                return Err("a shard answered a restore with something else".into());
            }
        }
        Ok(())
    }
}

/// One worker's shard: its references' alignments for every stream it has seen.
struct Shard {
    spec: ShardSpec,
    me: usize,
    peers: usize,
    streams: HashMap<u32, ShardScorer>,
    scores: Vec<(usize, SubsequenceMatch)>,
}

impl Shard {
    fn answer(&mut self, stream: u32, request: &[u8]) -> Answer {
        let request: Request = match postcard::from_bytes(request) {
            Ok(r) => r,
            Err(e) => return Answer::Failed(format!("a request does not decode: {e}")),
        };
        let (spec, me, peers) = (&self.spec, self.me, self.peers);
        let fresh = || ShardScorer::new(spec.references.clone(), me, peers, spec.decay);
        match request {
            Request::Score { position, query, best } => {
                let scorer = self.streams.entry(stream).or_insert_with(fresh);
                if scorer.pushed() != position {
                    return Answer::Failed(format!(
                        "stream {stream}: frame {position} asked of a shard that has seen {} frames",
                        scorer.pushed()
                    ));
                }
                self.scores.clear();
                scorer.score(&query, best as usize, &mut self.scores);
                Answer::Scores(self.scores.iter().map(|&(i, m)| (i as u32, m)).collect())
            }
            Request::Snapshot { position } => {
                let scorer = self.streams.entry(stream).or_insert_with(fresh);
                if scorer.pushed() != position {
                    return Answer::Failed(format!(
                        "stream {stream}: a snapshot after {position} frames of a shard that has seen {}",
                        scorer.pushed()
                    ));
                }
                Answer::States(scorer.states().to_vec())
            }
            Request::Restore { position, states } => {
                let mut scorer = fresh();
                match scorer.restore(position, states) {
                    Ok(()) => {
                        self.streams.insert(stream, scorer);
                        Answer::Restored
                    }
                    Err(e) => Answer::Failed(format!("stream {stream}: {e}")),
                }
            }
        }
    }
}

/// Bytes a worker's requests and answers put on the wire, read by [`run_streams`] for its summary.
#[derive(Debug, Default)]
struct LiveTraffic {
    /// Request bytes sent to other workers.
    request_bytes: AtomicU64,
    /// Answer bytes sent to other workers.
    answer_bytes: AtomicU64,
}

/// Serves the shards on this worker until every stream of the cluster has ended: takes its streams'
/// requests from `local`, and routes the answers back to them.
fn serve(
    worker: &mut Worker,
    spec: ShardSpec,
    local: Receiver<ToWorker>,
    traffic: &LiveTraffic,
) -> Result<(), ClusterError> {
    let (me, peers) = (worker.index(), worker.peers());
    let inbox: Rc<RefCell<Vec<AnswerRecord>>> = Rc::default();
    let sink = Rc::clone(&inbox);
    let probe = ProbeHandle::new();
    let answered = Rc::new(std::cell::Cell::new(0u64));
    let answered_in = Rc::clone(&answered);
    let mut input: Option<InputHandle<u64, timely::container::CapacityContainerBuilder<Vec<RequestRecord>>>> =
        Some(worker.dataflow::<u64, _, _>(|scope| {
            let (input, requests) = scope.new_input::<Vec<RequestRecord>>();
            let mut shard = Shard { spec, me, peers, streams: HashMap::new(), scores: Vec::new() };
            requests
                .unary(ExchangePact::new(|r: &RequestRecord| u64::from(r.0)), "shard", move |_, _| {
                    move |input, output| {
                        input.for_each(|time, data| {
                            let mut session = output.session(&time);
                            for (_, owner, stream, request) in data.drain(..) {
                                let answer = encode(&shard.answer(stream, &request));
                                if owner as usize != me {
                                    answered_in.set(answered_in.get() + answer.len() as u64);
                                }
                                session.give((owner, stream, me as u32, answer));
                            }
                        })
                    }
                })
                .unary(ExchangePact::new(|a: &AnswerRecord| u64::from(a.0)), "answers", move |_, _| {
                    move |input, output| {
                        input.for_each(|time, data| {
                            sink.borrow_mut().append(data);
                            // Nothing flows on: the output exists for the probe, which tells when every
                            // answer has been delivered.
                            let _ = output.session(&time);
                        })
                    }
                })
                .container::<Vec<()>>()
                .probe_with(&probe);
            input
        }));
    let mut routes: HashMap<u32, Sender<(u32, Answer)>> = HashMap::new();
    let mut sent = 0u64;
    loop {
        let mut sent_any = false;
        if let Some(handle) = input.as_mut() {
            loop {
                match local.try_recv() {
                    Ok(message) => match message {
                        ToWorker::Register { stream, answers } => {
                            routes.insert(stream, answers);
                        }
                        ToWorker::Send { stream, target, request } => {
                            sent_any = true;
                            let targets = match target {
                                Some(t) => t..t + 1,
                                None => 0..peers as u32,
                            };
                            for t in targets {
                                if t as usize != me {
                                    sent += request.len() as u64;
                                }
                                handle.send((t, me as u32, stream, request.clone()));
                            }
                        }
                        ToWorker::SendEach { stream, requests } => {
                            sent_any = true;
                            for (t, request) in requests.into_iter().enumerate() {
                                if t != me {
                                    sent += request.len() as u64;
                                }
                                handle.send((t as u32, me as u32, stream, request));
                            }
                        }
                    },
                    Err(TryRecvError::Empty) => break,
                    Err(TryRecvError::Disconnected) => {
                        // Every stream of this worker has ended: close the input; keep serving the others.
                        input = None;
                        break;
                    }
                }
            }
            if let Some(handle) = input.as_mut().filter(|_| sent_any) {
                // A new epoch flushes the exchange's per-worker buffers (a plain flush leaves them).
                let next = handle.time() + 1;
                handle.advance_to(next);
            }
        }
        if peer_lost().is_some() {
            break;
        }
        if input.is_none() && probe.done() {
            break;
        }
        // Woken by a stream's request (the client unparks this thread) or by arriving data.
        worker.step_or_park(Some(Duration::from_millis(20)));
        for (_, stream, shard, bytes) in inbox.borrow_mut().drain(..) {
            let answer = postcard::from_bytes(&bytes)
                .unwrap_or_else(|e| Answer::Failed(format!("an answer does not decode: {e}")));
            if let Some(route) = routes.get(&stream) {
                // A stream that has ended (its receiver dropped) needs no answer.
                let _ = route.send((shard, answer));
            }
        }
    }
    traffic.request_bytes.store(sent, Ordering::Relaxed);
    traffic.answer_bytes.store(answered.get(), Ordering::Relaxed);
    match peer_lost() {
        Some(message) => Err(ClusterError::PeerLost(message)),
        None => Ok(()),
    }
}

/// The streams of `0..streams` that this process runs (their owner is one of its workers).
pub fn local_streams(shape: &Shape, streams: usize) -> Vec<usize> {
    let first = shape.process * shape.workers;
    (0..streams)
        .filter(|&i| (first..first + shape.workers).contains(&super::streams::owner(i, shape.peers())))
        .collect()
}

/// Creates one stream's [`ShardClient`] (each call registers a new one with the stream's owner worker).
#[derive(Clone)]
pub struct ClientFactory {
    stream: u32,
    peers: usize,
    references: usize,
    to_worker: Sender<ToWorker>,
    wake: Thread,
}

impl std::fmt::Debug for ClientFactory {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "ClientFactory(stream {}, {} shards)", self.stream, self.peers)
    }
}

impl ClientFactory {
    /// A client for the stream, registered with its owner worker.
    pub fn client(&self) -> ShardClient {
        // A stream has one request in flight, answered once by each shard: `peers` answers at most.
        let (answers_in, answers) = crossbeam_channel::bounded(self.peers);
        let message = ToWorker::Register { stream: self.stream, answers: answers_in };
        // A stopped worker shows at the first request.
        let _ = self.to_worker.send(message);
        ShardClient {
            stream: self.stream,
            peers: self.peers,
            references: self.references,
            to_worker: self.to_worker.clone(),
            answers,
            wake: self.wake.clone(),
        }
    }
}

/// Lowers this (stream) thread's scheduling priority below the workers': every stream waits for the
/// workers' shards, so a worker starved of the CPU by the streams' own work (strain, signatures) would stall
/// them all, while a stream that waits stalls only itself. Measured with `examples/live_cluster.rs` at 48
/// streams against 2,000 references on 2 cores (docs/scaling.md). Linux only (its nice value is per thread);
/// elsewhere, and if the call is refused, the thread keeps its priority.
fn yield_to_the_workers() {
    #[cfg(target_os = "linux")]
    // SAFETY: plain system calls on this thread's own id; a refusal is ignored.
    unsafe {
        let me = libc::gettid() as libc::id_t;
        let now = libc::getpriority(libc::PRIO_PROCESS, me);
        libc::setpriority(libc::PRIO_PROCESS, me, (now + STREAM_NICENESS).min(19));
    }
}

/// How much lower a stream thread's priority is than a worker's (nice steps; each is about 1.25× less CPU
/// under contention).
#[cfg(target_os = "linux")]
const STREAM_NICENESS: libc::c_int = 5;

/// What [`run_streams`] measured on this process.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct LiveSummary {
    /// Per local worker: (global index, request bytes sent to other workers, answer bytes sent to others).
    pub workers: Vec<(usize, u64, u64)>,
}

/// Runs this process's share of `streams` live streams on the cluster `shape`: `run(i, clients)` runs
/// stream `i` (on a thread of its own) and is given, when `spec` is some, the factory of its clients to
/// the sharded references; the results come back in stream order. Without `spec` (no per-frame matching)
/// nothing is exchanged and no timely worker starts. A lost peer process gives
/// [`ClusterError::PeerLost`] (the streams' checkpoints are what a restart resumes from).
pub fn run_streams<R, F>(
    shape: &Shape,
    spec: Option<ShardSpec>,
    streams: usize,
    run: F,
) -> Result<(Vec<(usize, R)>, LiveSummary), ClusterError>
where
    R: Send,
    F: Fn(usize, Option<ClientFactory>) -> R + Sync,
{
    let mine = local_streams(shape, streams);
    let Some(spec) = spec else {
        let results = std::thread::scope(|scope| {
            let run = &run;
            let handles: Vec<_> = mine.iter().map(|&i| (i, scope.spawn(move || run(i, None)))).collect();
            handles.into_iter().map(|(i, h)| (i, h.join().unwrap_or_else(|p| std::panic::resume_unwind(p)))).collect()
        });
        return Ok((results, LiveSummary::default()));
    };
    let references = spec.references.len();
    let (peers, workers, first) = (shape.peers(), shape.workers, shape.process * shape.workers);
    let channels: Vec<(Sender<ToWorker>, Receiver<ToWorker>)> =
        // Per worker: each of its streams registers once and has one request in flight at a time.
        (0..workers).map(|_| crossbeam_channel::bounded(2 * streams + 1)).collect();
    let receivers: Arc<Mutex<Vec<Option<Receiver<ToWorker>>>>> =
        Arc::new(Mutex::new(channels.iter().map(|(_, r)| Some(r.clone())).collect()));
    let senders: Vec<Sender<ToWorker>> = channels.into_iter().map(|(s, _)| s).collect();
    let traffic: Arc<Vec<LiveTraffic>> = Arc::new((0..workers).map(|_| LiveTraffic::default()).collect());
    let (threads_in, threads) = crossbeam_channel::bounded::<(usize, Thread)>(workers);
    let worker_traffic = Arc::clone(&traffic);
    let guards = start_workers(shape, move |worker: &mut Worker| {
        let local = worker.index() - first;
        let receiver = receivers.lock().expect("not poisoned")[local].take().expect("one receiver per worker");
        let _ = threads_in.send((local, std::thread::current()));
        serve(worker, spec.clone(), receiver, &worker_traffic[local])
    })?;
    let mut wake: Vec<Option<Thread>> = vec![None; workers];
    for _ in 0..workers {
        let (local, thread) = threads
            .recv_timeout(Duration::from_secs(60))
            .map_err(|_| ClusterError::Timely("a worker never started".into()))?;
        wake[local] = Some(thread);
    }
    let results = std::thread::scope(|scope| {
        let run = &run;
        let handles: Vec<_> = mine
            .iter()
            .map(|&i| {
                let owner = super::streams::owner(i, peers) - first;
                let factory = ClientFactory {
                    stream: i as u32,
                    peers,
                    references,
                    to_worker: senders[owner].clone(),
                    wake: wake[owner].clone().expect("every worker started"),
                };
                (
                    i,
                    scope.spawn(move || {
                        yield_to_the_workers();
                        run(i, Some(factory))
                    }),
                )
            })
            .collect();
        handles.into_iter().map(|(i, h)| (i, h.join())).collect::<Vec<_>>()
    });
    // Every local stream has ended: the workers close their inputs and leave once the cluster has.
    drop(senders);
    for t in wake.iter().flatten() {
        t.unpark();
    }
    let outcomes = join_workers(guards)?;
    let mut summary = LiveSummary::default();
    for (k, outcome) in outcomes.into_iter().enumerate() {
        match outcome {
            Ok(Ok(())) => {}
            Ok(Err(e)) => return Err(e),
            Err(message) => return Err(ClusterError::Worker { worker: first + k, message }),
        }
        let t = &traffic[k];
        summary.workers.push((
            first + k,
            t.request_bytes.load(Ordering::Relaxed),
            t.answer_bytes.load(Ordering::Relaxed),
        ));
    }
    let mut done = Vec::with_capacity(results.len());
    for (i, r) in results {
        match r {
            Ok(r) => done.push((i, r)),
            Err(p) => std::panic::resume_unwind(p),
        }
    }
    Ok((done, summary))
}
