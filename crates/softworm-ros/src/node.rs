//! The shell: DDS participant, node, publishers, servers and the tasks that serve them. One
//! thread runs a single-threaded tokio executor with every task; a second thread carries the
//! runtime's events (a std channel) into it.

use crate::translate::{self, PARAMETERS, ParamValue, RecordingInfo};
use crate::wire::*;
use crate::{RosError, RosOptions};
use ros2_client::action::{ActionServerQosPolicies, GoalEndStatus};
use ros2_client::dds::rustdds::DomainParticipantBuilder;
use ros2_client::log::LogLevel;
use ros2_client::qos::{Durability, History, WhenFull};
use ros2_client::{
    ActionTypeName, AsyncActionServer, Context, Message, MessageTypeName, Name, Node,
    NodeLoggingHandle, NodeName, NodeOptions, ParameterValue, Publisher, QosProfile, RosoutRaw,
    Server, ServiceMapping, ServiceTypeName,
};
use softworm_record::interfaces::{
    CrawlFeedback, CrawlGoal, CrawlResult, InsertFeedback, InsertGoal, InsertResult,
    SetSegmentPressureRequest, SetSegmentPressureResponse, WormState,
};
use softworm_record::{DiagnosticArray, FluidPressure, TransitionEvent, scene};
use softworm_runtime::{
    Event, GoalKind, GoalProgress, GoalResult, Handle, Reply, Request, RuntimeError, Snapshot,
};
use std::future::Future;
use std::net::Ipv4Addr;
use std::rc::Rc;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::Duration;
use tokio::sync::mpsc::{UnboundedReceiver, UnboundedSender, unbounded_channel};
use tokio::task::spawn_local;

/// How long the node waits for the loop to answer a request it forwards.
const REPLY_TIMEOUT: Duration = Duration::from_secs(10);
/// A lifecycle transition may wait for a board to connect (the driver retries).
const TRANSITION_TIMEOUT: Duration = Duration::from_secs(60);
/// How long a finished goal's result waits for the client to ask for it.
const RESULT_WAIT: Duration = Duration::from_secs(600);
/// How often the parameters are brought in line with the runtime's tunables (another
/// surface may have changed them).
const PARAMETER_SYNC: Duration = Duration::from_secs(1);
/// Rate of `/tf` and the `scene` markers (Hz): enough for a smooth view of a worm that moves
/// millimetres per second.
const SCENE_HZ: f64 = 10.0;
/// Events queued between the loop and the node (the loop drops and counts beyond this).
const EVENT_QUEUE: usize = 4096;

/// A running ROS 2 node over a runtime [`Handle`], supervised: when its DDS participant dies
/// (RustDDS ends its event loop on an interrupted `poll`, as after SIGSTOP/SIGCONT) or its
/// thread panics, it is reported (`Health::surfaces`, an event, `/rosout` once back) and
/// rebuilt in place with the same names; the lifecycle lives in the runtime, so it is kept; a
/// goal taken over ROS is cancelled to its safe state (its action client cannot get the
/// result from the new node). Dropping it stops it.
pub struct RosNode {
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
    fully_qualified_name: String,
}

impl RosNode {
    /// Creates the participant and the node with every topic, service, action and parameter,
    /// and runs it on threads of its own. Returns once the node is on the graph, and once no
    /// other node of the same name answered within the duplicate-check window
    /// ([`RosOptions::duplicate_check`]: [`RosError::Taken`] if one did).
    pub fn start(handle: Handle, opts: RosOptions) -> Result<RosNode, RosError> {
        opts.validate()?;
        // Checked here so a bad name is an error of `start`, not of the thread.
        let node_name = NodeName::new(&opts.namespace, &opts.node_name).map_err(|e| {
            RosError::Options(format!(
                "namespace {:?} / node name {:?}: {e:?} (use /a/b and letters, digits, _)",
                opts.namespace, opts.node_name
            ))
        })?;
        let fully_qualified_name = node_name.fully_qualified_name();
        let stop = Arc::new(AtomicBool::new(false));
        let (ready_tx, ready_rx) = std::sync::mpsc::sync_channel::<Result<(), RosError>>(1);
        let reporter = handle.surface("ros");
        let st = stop.clone();
        let h = handle.clone();
        let mut ready = Some(ready_tx);
        let thread = softworm_runtime::spawn_supervised(
            &handle,
            reporter,
            opts.restart,
            stop.clone(),
            move |rep, attempt| run_once(&h, &opts, &node_name, rep, attempt, &st, &mut ready),
        )
        .map_err(|e| RosError::Thread(e.to_string()))?;
        let mut me = RosNode {
            stop,
            thread: Some(thread),
            fully_qualified_name,
        };
        match ready_rx.recv_timeout(Duration::from_secs(60)) {
            Ok(Ok(())) => Ok(me),
            Ok(Err(e)) => {
                me.shutdown();
                Err(e)
            }
            Err(_) => {
                me.shutdown();
                Err(RosError::Thread(
                    "the node did not come up within 60 s".into(),
                ))
            }
        }
    }

    /// The node's fully qualified name (`/softworm/wormd`).
    pub fn fully_qualified_name(&self) -> &str {
        &self.fully_qualified_name
    }

    /// Takes the node off the graph and ends its threads (the runtime keeps running).
    pub fn stop(mut self) {
        self.shutdown();
    }

    fn shutdown(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

impl Drop for RosNode {
    fn drop(&mut self) {
        self.shutdown();
    }
}

/// How often the node looks at its DDS participant's threads.
const DDS_WATCH: Duration = Duration::from_millis(200);

/// One life of the node: built, served until it is asked to stop (`Ok`) or its DDS
/// participant dies (`Err`, and the supervisor builds it again).
fn run_once(
    handle: &Handle,
    opts: &RosOptions,
    node_name: &NodeName,
    rep: &softworm_runtime::SurfaceReporter,
    attempt: u32,
    stop: &Arc<AtomicBool>,
    ready: &mut Option<std::sync::mpsc::SyncSender<Result<(), RosError>>>,
) -> Result<(), String> {
    // Subscribe before anything else so no event is missed.
    let events = handle.subscribe(EVENT_QUEUE);
    let bridge_stop = Arc::new(AtomicBool::new(false));
    let (ev_tx, ev_rx) = unbounded_channel();
    let flag = bridge_stop.clone();
    let bridge_thread = std::thread::Builder::new()
        .name("softworm-ros-events".into())
        .spawn(move || bridge(events, ev_tx, flag))
        .map_err(|e| e.to_string())?;
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_time()
        .build()
        .map_err(|e| e.to_string())?;
    let local = tokio::task::LocalSet::new();
    let goals = Rc::new(RosGoals::default());
    // The node comes out of the executor so that its tasks (publishers, servers) end
    // before its DDS participant does.
    let (node, result) =
        local.block_on(&rt, async {
            let before = crate::dds_watch::rustdds_threads();
            let (node, sim_stamps) = match build(
                handle.clone(),
                opts,
                node_name.clone(),
                ev_rx,
                goals.clone(),
            ) {
                Ok(n) => n,
                Err(e) => {
                    return match ready.take() {
                        Some(r) => {
                            let _ = r.send(Err(e));
                            (None, Ok(()))
                        }
                        None => (None, Err(e.to_string())),
                    };
                }
            };
            let watch = crate::dds_watch::DdsWatch::since(&before);
            if let Some(r) = ready.take() {
                // First start: is another node of this name already on the graph?
                if let Some(other) = duplicate(&node, opts).await {
                    node.stop_spinner();
                    let _ = r.send(Err(RosError::Taken(other)));
                    return (Some(node), Ok(()));
                }
                let _ = r.send(Ok(()));
            }
            rep.up(format!(
                "{} on domain {} ({} DDS threads watched)",
                node.fully_qualified_name(),
                opts.domain_id,
                watch.len()
            ));
            if attempt > 0 {
                let log = node.logging_handle();
                log.rosout_raw(
                ros2_client::builtin_interfaces::Time::now(),
                LogLevel::Warn,
                &node.fully_qualified_name().trim_start_matches('/').replace('/', "."),
                &format!(
                    "the ROS node was rebuilt after its DDS participant died ({} restarts); the \
                     lifecycle state is kept",
                    rep.restarts()
                ),
                file!(),
                "",
                line!(),
            );
            }
            let mut sync = tokio::time::interval(PARAMETER_SYNC);
            let mut tick = tokio::time::interval(DDS_WATCH);
            let end = loop {
                tokio::select! {
                    _ = sync.tick() => sync_parameters(&node, handle),
                    _ = tick.tick() => {
                        if stop.load(Ordering::SeqCst) {
                            break Ok(());
                        }
                        follow_sim_time(&node, opts, &sim_stamps);
                        handle.test_hook_surface("ros");
                        if let Some(why) = watch.dead() {
                            break Err(why);
                        }
                    }
                }
            };
            node.stop_spinner();
            (Some(node), end)
        });
    drop(local);
    drop(node);
    drop(rt);
    bridge_stop.store(true, Ordering::SeqCst);
    let _ = bridge_thread.join();
    if result.is_err()
        && let Some(id) = goals.running()
    {
        // Its action client cannot get the result from the next node: end it safely.
        let _ = handle.request(Request::CancelGoal);
        tracing::warn!("ros: goal {id} was taken over ROS: cancelled to its safe state");
    }
    result
}

/// Waits out the duplicate-check window for another node with this name on the graph
/// (its `ros_discovery_info`, which every ROS 2 node publishes); says which.
async fn duplicate(node: &Node, opts: &RosOptions) -> Option<String> {
    if opts.duplicate_check.is_zero() {
        return None;
    }
    let rx = node.status_receiver()?;
    let deadline = tokio::time::Instant::now() + opts.duplicate_check;
    loop {
        let ev = tokio::select! {
            e = rx.recv() => e.ok()?,
            _ = tokio::time::sleep_until(deadline) => return None,
        };
        if let ros2_client::NodeEvent::ParticipantEntities(info) = ev {
            for n in info.nodes() {
                if n.namespace() == opts.namespace && n.name() == opts.node_name {
                    return Some(format!(
                        "another node {}/{} is on ROS domain {} (another wormd?): stop it, or \
                         give this one another namespace (--namespace, ros.namespace) or domain \
                         (ROS_DOMAIN_ID)",
                        opts.namespace, opts.node_name, opts.domain_id
                    ));
                }
            }
        }
    }
}

/// The goal a ROS action client is waiting for, if any.
#[derive(Default)]
struct RosGoals {
    running: std::cell::Cell<Option<u64>>,
}

impl RosGoals {
    fn running(&self) -> Option<u64> {
        self.running.get()
    }
}

/// Carries runtime events into the executor (the std receiver blocks; the executor must not).
fn bridge(
    events: std::sync::mpsc::Receiver<Event>,
    tx: UnboundedSender<Event>,
    stop: Arc<AtomicBool>,
) {
    use std::sync::mpsc::RecvTimeoutError;
    while !stop.load(Ordering::SeqCst) {
        match events.recv_timeout(Duration::from_millis(100)) {
            Ok(e) => {
                if tx.send(e).is_err() {
                    return;
                }
            }
            Err(RecvTimeoutError::Timeout) => {}
            Err(RecvTimeoutError::Disconnected) => return,
        }
    }
}

fn dds<E: std::fmt::Debug>(what: &str) -> impl FnOnce(E) -> RosError + '_ {
    move |e| RosError::Dds(format!("{what}: {e:?}"))
}

fn name(ns: &str, base: &str) -> Result<Name, RosError> {
    Name::new(ns, base).map_err(|e| {
        RosError::Options(format!(
            "{ns}/{base} is not a valid ROS name ({e:?}): segment names must make valid names"
        ))
    })
}

/// Topics: reliable (as rclpy subscribes by default), never waiting when a reader is slow.
fn topic_qos() -> QosProfile {
    QosProfile::publisher_default()
        .reliability_reliable(WhenFull::Fail)
        .durability(Durability::Volatile)
        .history(History::KeepLast { depth: 10 })
}

fn service_qos() -> QosProfile {
    QosProfile::publisher_default()
        .reliability_reliable(WhenFull::DEFAULT)
        .durability(Durability::Volatile)
        .history(History::KeepLast { depth: 10 })
}

/// `/rosout` plus `tracing`, from any task.
#[derive(Clone)]
struct Log {
    handle: Rc<NodeLoggingHandle>,
    name: String,
    clock: Stamps,
}

impl Log {
    fn log(&self, level: LogLevel, msg: &str) {
        self.handle.rosout_raw(
            ros2_client::builtin_interfaces::Time::from_nanos(
                self.clock.now_ns().min(i64::MAX as u64) as i64,
            ),
            level,
            &self.name,
            msg,
            file!(),
            "",
            line!(),
        );
    }
    fn info(&self, msg: &str) {
        self.log(LogLevel::Info, msg);
    }
    fn warn(&self, msg: &str) {
        self.log(LogLevel::Warn, msg);
    }
    fn error(&self, msg: &str) {
        self.log(LogLevel::Error, msg);
    }
}

fn publisher<T: serde::Serialize>(
    node: &mut Node,
    topic: &Name,
    pkg: &str,
    ty: &str,
    qos: QosProfile,
) -> Result<Publisher<Wire<T>>, RosError> {
    let t = node
        .create_topic(topic, MessageTypeName::new(pkg, ty), &qos)
        .map_err(dds("topic"))?;
    node.create_publisher(&t, Some(qos))
        .map_err(dds("publisher"))
}

fn server<Req, Resp>(
    node: &mut Node,
    service: &Name,
    pkg: &str,
    ty: &str,
) -> Result<Server<Wire<Req>, Wire<Resp>>, RosError>
where
    Wire<Req>: Message + Clone + 'static,
    Wire<Resp>: Message + 'static,
{
    node.create_server(
        ServiceMapping::Enhanced,
        service,
        &ServiceTypeName::new(pkg, ty),
        service_qos(),
        service_qos(),
    )
    .map_err(dds("service"))
}

/// Answers each request of a server in turn; a request that cannot be read is logged.
fn serve<Req, Resp, F, Fut>(srv: Server<Wire<Req>, Wire<Resp>>, log: Log, f: F)
where
    Wire<Req>: Message + Clone + 'static,
    Wire<Resp>: Message + 'static,
    F: Fn(Req) -> Fut + 'static,
    Fut: Future<Output = Resp>,
{
    spawn_local(async move {
        loop {
            match srv.async_receive_request().await {
                Ok((id, Wire(req))) => {
                    let resp = f(req).await;
                    if let Err(e) = srv.async_send_response(id, Wire(resp)).await {
                        tracing::warn!("service response not sent: {e:?}");
                    }
                }
                Err(e) => log.warn(&format!("a service request could not be read: {e:?}")),
            }
        }
    });
}

/// Forwards a request to the loop and waits for its answer without blocking the executor.
async fn ask(h: &Handle, r: Request) -> Reply {
    ask_within(h, r, REPLY_TIMEOUT).await
}

async fn ask_within(h: &Handle, r: Request, limit: Duration) -> Reply {
    let refuse = |message: String| Reply::refused(softworm_runtime::Refusal::Internal, message);
    match h.request(r) {
        Ok(rx) => match tokio::time::timeout(limit, rx).await {
            Ok(Ok(reply)) => reply,
            Ok(Err(_)) => refuse(RuntimeError::Gone.to_string()),
            Err(_) => refuse(RuntimeError::Timeout(limit).to_string()),
        },
        Err(e) => refuse(e.to_string()),
    }
}

/// The parameter's value as a tunable, or why not.
fn param_value(name: &str, value: &ParameterValue) -> Result<ParamValue, String> {
    match value {
        ParameterValue::Double(v) => Ok(ParamValue::Double(*v)),
        ParameterValue::String(s) => Ok(ParamValue::Text(s.clone())),
        ParameterValue::NotSet => Err(format!(
            "{name} is one of the gait's tunables and cannot be undeclared"
        )),
        other => Err(translate::wrong_type(name, other)),
    }
}

/// A tunable as the node shows it.
fn ros_value(v: ParamValue) -> ParameterValue {
    match v {
        ParamValue::Double(v) => ParameterValue::Double(v),
        ParamValue::Text(s) => ParameterValue::String(s),
    }
}

/// Applies a parameter to the runtime (the model plans with it first; a value it cannot
/// honour is refused with its reason). Runs on the executor's thread, which the spinner
/// shares: the planning is short, and the control loop is never waited on for longer than
/// one adoption.
fn apply_parameter(h: &Handle, name: &str, value: &ParameterValue) -> Result<(), String> {
    if !PARAMETERS.contains(&name) {
        return Ok(());
    }
    let v = param_value(name, value)?;
    let now = h.tunables();
    if translate::tunable(&now, name).as_ref() == Some(&v) {
        return Ok(());
    }
    let t = translate::with_tunable(&now, name, &v)?;
    t.validate().map_err(|e| e.to_string())?;
    match h.request_blocking(Request::SetTunables(t), REPLY_TIMEOUT) {
        Ok(r) if r.ok => Ok(()),
        Ok(r) => Err(format!("{name} = {} refused: {}", shown(&v), r.message)),
        Err(e) => Err(e.to_string()),
    }
}

/// A value as a user typed it.
fn shown(v: &ParamValue) -> String {
    match v {
        ParamValue::Double(v) => v.to_string(),
        ParamValue::Text(s) => format!("{s:?}"),
    }
}

/// Shows tunables changed by another surface as the parameters' values (and on
/// `/parameter_events`); the set action sees the value in force and does nothing.
fn sync_parameters(node: &Node, h: &Handle) {
    let t = h.tunables();
    for p in PARAMETERS {
        let Some(v) = translate::tunable(&t, p).map(ros_value) else {
            continue;
        };
        if node.get_parameter(p).as_ref() != Some(&v)
            && let Err(e) = node.set_parameter(p, v)
        {
            tracing::warn!("parameter {p} not brought in line with the runtime: {e}");
        }
    }
}

/// The node's clock for its stamps: the wall's, or the simulated worm's while
/// `use_sim_time` is true there (the same time `/clock` carries).
#[derive(Clone)]
struct Stamps {
    handle: Handle,
    sim: Arc<AtomicBool>,
}

impl Stamps {
    /// Whether stamps are simulated time.
    fn simulated(&self) -> bool {
        self.sim.load(Ordering::Relaxed)
    }

    /// Now, in nanoseconds on the node's clock.
    fn now_ns(&self) -> u64 {
        if self.simulated() {
            sim_ns(self.handle.snapshot().time_s)
        } else {
            unix_ns()
        }
    }

    /// The snapshot with its stamp on the node's clock.
    fn snapshot(&self) -> softworm_runtime::Snapshot {
        let mut s = self.handle.snapshot();
        if self.simulated() {
            s.unix_ns = sim_ns(s.time_s);
        }
        s
    }
}

/// Simulated seconds as the nanoseconds of a stamp.
fn sim_ns(time_s: f64) -> u64 {
    if time_s.is_finite() && time_s > 0.0 {
        (time_s * 1e9) as u64
    } else {
        0
    }
}

/// `use_sim_time` as the node's parameter has it now: followed on the simulated worm; on a
/// board there is no simulated clock to follow, which is said once.
fn follow_sim_time(node: &Node, opts: &RosOptions, sim: &AtomicBool) {
    let wanted = matches!(
        node.get_parameter("use_sim_time"),
        Some(ParameterValue::Boolean(true))
    );
    let was = sim.swap(wanted && opts.sim_clock, Ordering::Relaxed);
    if wanted && !opts.sim_clock && !was {
        static SAID: AtomicBool = AtomicBool::new(false);
        if !SAID.swap(true, Ordering::Relaxed) {
            tracing::warn!(
                "use_sim_time is true, but this node runs a board: its stamps stay wall time and it publishes no /clock"
            );
        }
    }
}

/// Builds the node and spawns its tasks on the current `LocalSet`.
fn build(
    handle: Handle,
    opts: &RosOptions,
    node_name: NodeName,
    events: UnboundedReceiver<Event>,
    goals: Rc<RosGoals>,
) -> Result<(Node, Arc<AtomicBool>), RosError> {
    let mut builder = DomainParticipantBuilder::new(opts.domain_id);
    if opts.localhost_only {
        builder = builder.with_only_networks([Ipv4Addr::LOCALHOST]);
    }
    let participant = builder.build().map_err(dds("domain participant"))?;
    let context = Context::from_domain_participant(participant).map_err(dds("context"))?;

    let t = handle.tunables();
    let mut node_opts = NodeOptions::new()
        .enable_rosout(true)
        .start_parameter_services(true);
    for p in PARAMETERS {
        let v = translate::tunable(&t, p).map_or(ParameterValue::NotSet, ros_value);
        node_opts = node_opts.declare_parameter(p, v);
    }
    let vh = handle.clone();
    node_opts = node_opts
        .parameter_validator(Box::new(|name, value| {
            if PARAMETERS.contains(&name) {
                // Type and range of the value alone (planning comes in the set action).
                translate::check_value(name, &param_value(name, value)?)?;
            }
            Ok(())
        }))
        .parameter_set_action(Box::new(move |name, value| {
            apply_parameter(&vh, name, value)
        }));
    let mut node = context
        .new_node(node_name, node_opts)
        .map_err(dds("node"))?;

    if opts.use_sim_time {
        node.set_parameter("use_sim_time", ParameterValue::Boolean(true))
            .map_err(|e| RosError::Options(format!("use_sim_time: {e}")))?;
    }
    let sim_stamps = Arc::new(AtomicBool::new(opts.sim_clock && opts.use_sim_time));
    let stamps = Stamps {
        handle: handle.clone(),
        sim: sim_stamps.clone(),
    };
    let log = Log {
        handle: Rc::new(node.logging_handle()),
        name: node
            .fully_qualified_name()
            .trim_start_matches('/')
            .replace('/', "."),
        clock: stamps.clone(),
    };
    let private = opts.node_name.as_str();

    // Topics.
    let snap = handle.snapshot();
    let seg_names = translate::segment_names(&snap);
    let mut seg_pubs = Vec::new();
    for s in &seg_names {
        let p = publisher::<FluidPressure>(
            &mut node,
            &name(s, "pressure")?,
            "sensor_msgs",
            "FluidPressure",
            topic_qos(),
        )?;
        let sp = publisher::<FluidPressure>(
            &mut node,
            &name(s, "setpoint")?,
            "sensor_msgs",
            "FluidPressure",
            topic_qos(),
        )?;
        seg_pubs.push((p, sp));
    }
    let state_pub = publisher::<WormState>(
        &mut node,
        &name("", "state")?,
        "softworm_interfaces",
        "WormState",
        topic_qos(),
    )?;
    let diag_pub = publisher::<DiagnosticArray>(
        &mut node,
        &name("/", "diagnostics")?,
        "diagnostic_msgs",
        "DiagnosticArray",
        topic_qos(),
    )?;
    let transition_pub = publisher::<TransitionEvent>(
        &mut node,
        &name(private, "transition_event")?,
        "lifecycle_msgs",
        "TransitionEvent",
        topic_qos(),
    )?;

    // Services.
    let change_state = server::<ChangeStateRequest, ChangeStateResponse>(
        &mut node,
        &name(private, "change_state")?,
        "lifecycle_msgs",
        "ChangeState",
    )?;
    let get_state = server::<Empty, GetStateResponse>(
        &mut node,
        &name(private, "get_state")?,
        "lifecycle_msgs",
        "GetState",
    )?;
    let get_states = server::<Empty, GetAvailableStatesResponse>(
        &mut node,
        &name(private, "get_available_states")?,
        "lifecycle_msgs",
        "GetAvailableStates",
    )?;
    let get_transitions = server::<Empty, GetAvailableTransitionsResponse>(
        &mut node,
        &name(private, "get_available_transitions")?,
        "lifecycle_msgs",
        "GetAvailableTransitions",
    )?;
    let mut triggers = Vec::new();
    for (n, r) in [
        ("vent", Request::Vent),
        ("stop", Request::Stop),
        ("clear_faults", Request::ClearFaults),
    ] {
        triggers.push((
            server::<Empty, TriggerResponse>(&mut node, &name("", n)?, "std_srvs", "Trigger")?,
            r,
        ));
    }
    let set_pressure = server::<SetSegmentPressureRequest, SetSegmentPressureResponse>(
        &mut node,
        &name("", "set_segment_pressure")?,
        "softworm_interfaces",
        "SetSegmentPressure",
    )?;

    // Actions.
    let crawl = AsyncActionServer::new(
        node.create_action_server::<Wire<CrawlGoal>, Wire<CrawlResult>, Wire<CrawlFeedback>>(
            ServiceMapping::Enhanced,
            &name("", "crawl")?,
            &ActionTypeName::new("softworm_interfaces", "Crawl"),
            action_qos(),
        )
        .map_err(dds("crawl action"))?,
    );
    let insert = AsyncActionServer::new(
        node.create_action_server::<Wire<InsertGoal>, Wire<InsertResult>, Wire<InsertFeedback>>(
            ServiceMapping::Enhanced,
            &name("", "insert")?,
            &ActionTypeName::new("softworm_interfaces", "Insert"),
            action_qos(),
        )
        .map_err(dds("insert action"))?,
    );

    let spinner = node.spinner().map_err(dds("spinner"))?;
    spawn_local(async move {
        if let Err(e) = spinner.spin().await {
            tracing::error!("ROS spinner ended: {e:?}");
        }
    });

    // Lifecycle services.
    {
        let h = handle.clone();
        let log = log.clone();
        serve(change_state, log.clone(), move |req: ChangeStateRequest| {
            let h = h.clone();
            let log = log.clone();
            async move {
                let from = h.snapshot().lifecycle;
                let t = match translate::resolve_transition(from, &req.transition) {
                    Ok(t) => t,
                    Err(why) => {
                        log.warn(&format!("change_state refused: {why}"));
                        return ChangeStateResponse { success: false };
                    }
                };
                let r = ask_within(&h, Request::Lifecycle(t), TRANSITION_TIMEOUT).await;
                if !r.ok {
                    log.warn(&format!(
                        "change_state {} refused: {}",
                        t.label(),
                        r.message
                    ));
                }
                ChangeStateResponse { success: r.ok }
            }
        });
    }
    {
        let h = handle.clone();
        serve(get_state, log.clone(), move |_: Empty| {
            let s = h.snapshot().lifecycle;
            async move {
                GetStateResponse {
                    current_state: translate::state_msg(s),
                }
            }
        });
    }
    serve(get_states, log.clone(), |_: Empty| async {
        GetAvailableStatesResponse {
            available_states: translate::available_states(),
        }
    });
    {
        let h = handle.clone();
        serve(get_transitions, log.clone(), move |_: Empty| {
            let s = h.snapshot().lifecycle;
            async move {
                GetAvailableTransitionsResponse {
                    available_transitions: translate::available_transitions(s),
                }
            }
        });
    }
    for (srv, request) in triggers {
        let h = handle.clone();
        serve(srv, log.clone(), move |_: Empty| {
            let h = h.clone();
            let request = request.clone();
            async move {
                let r = ask(&h, request).await;
                TriggerResponse {
                    success: r.ok,
                    message: r.message,
                }
            }
        });
    }
    {
        let h = handle.clone();
        serve(
            set_pressure,
            log.clone(),
            move |req: SetSegmentPressureRequest| {
                let h = h.clone();
                async move {
                    let r = ask(
                        &h,
                        Request::SetSegmentPressure {
                            segment: req.segment,
                            pressure_pa: req.pressure_pa,
                        },
                    )
                    .await;
                    SetSegmentPressureResponse {
                        success: r.ok,
                        message: r.message,
                    }
                }
            },
        );
    }

    // /clock at the simulated worm's time (the standard type, as a simulator publishes it).
    if opts.sim_clock {
        let clock_pub = publisher::<Clock>(
            &mut node,
            &name("/", "clock")?,
            "rosgraph_msgs",
            "Clock",
            QosProfile::publisher_default()
                .reliability_best_effort()
                .durability(Durability::Volatile)
                .history(History::KeepLast { depth: 1 }),
        )?;
        let h = handle.clone();
        every(opts.rates.pressure_hz, move || {
            let t = sim_ns(h.snapshot().time_s);
            let _ = clock_pub.publish(Wire(Clock {
                clock: softworm_record::Time::from_nanos(t),
            }));
        });
    }

    // The worm in 3D: its frames on /tf and its bodies as markers.
    if let Some(shape) = opts.scene.clone() {
        let tf_pub = publisher::<scene::TfMessage>(
            &mut node,
            &name("/", "tf")?,
            "tf2_msgs",
            "TFMessage",
            QosProfile::publisher_default()
                .reliability_reliable(WhenFull::Fail)
                .durability(Durability::Volatile)
                .history(History::KeepLast { depth: 100 }),
        )?;
        let scene_pub = publisher::<scene::MarkerArray>(
            &mut node,
            &name("", "scene")?,
            "visualization_msgs",
            "MarkerArray",
            topic_qos(),
        )?;
        let h = stamps.clone();
        every(SCENE_HZ, move || {
            let s = h.snapshot();
            let (tf, markers) = translate::scene(&s, &shape);
            let _ = tf_pub.publish(Wire(tf));
            let _ = scene_pub.publish(Wire(markers));
        });
    }

    // Publishing on timers.
    {
        let h = stamps.clone();
        let names = seg_names.clone();
        every(opts.rates.pressure_hz, move || {
            let s = h.snapshot();
            for ((p, sp), (pm, spm)) in seg_pubs.iter().zip(translate::pressures(&s, &names)) {
                // A full send window (a slow reader) drops this sample, never waits.
                let _ = p.publish(Wire(pm));
                let _ = sp.publish(Wire(spm));
            }
        });
    }
    {
        let h = stamps.clone();
        let names = seg_names.clone();
        let node_label = opts.node_name.clone();
        every(opts.rates.state_hz, move || {
            let s = h.snapshot();
            let _ = state_pub.publish(Wire(translate::worm_state(&s, &names, &node_label)));
        });
    }
    {
        let h = stamps.clone();
        let node_label = opts.node_name.clone();
        let rec = RecordingInfo {
            target: opts.recording.clone().unwrap_or_default(),
        };
        let hw = opts.hardware.clone();
        every(opts.rates.diagnostics_hz, move || {
            let s = h.snapshot();
            let _ = diag_pub.publish(Wire(translate::diagnostics(&s, &node_label, &rec, &hw)));
        });
    }

    // Events: lifecycle, faults, info to their topics; goal progress to the actions.
    let (crawl_tx, crawl_rx) = unbounded_channel();
    let (insert_tx, insert_rx) = unbounded_channel();
    {
        let log = log.clone();
        let clock = stamps.clone();
        let mut events = events;
        spawn_local(async move {
            while let Some(e) = events.recv().await {
                match e {
                    Event::Lifecycle {
                        from,
                        to,
                        transition,
                    } => {
                        let now = clock.now_ns();
                        let _ = transition_pub
                            .publish(Wire(translate::transition_event(now, from, to, transition)));
                        log.info(&format!(
                            "lifecycle: {} -> {} ({transition})",
                            from.label(),
                            to.label()
                        ));
                    }
                    Event::Fault { kind, message } => {
                        log.error(&format!("fault ({kind}): {message}"));
                    }
                    Event::Info { warning, message } => {
                        if warning {
                            log.warn(&message);
                        } else {
                            log.info(&message);
                        }
                    }
                    Event::Supervision {
                        subject,
                        level,
                        message,
                    } => {
                        let m = format!("{subject}: {message}");
                        match level {
                            0 => log.info(&m),
                            1 => log.warn(&m),
                            _ => log.error(&m),
                        }
                    }
                    Event::Handled { request, reply, .. } => {
                        if reply.ok {
                            log.info(&format!("{request}: {}", reply.message));
                        } else {
                            log.warn(&format!("{request} refused: {}", reply.message));
                        }
                    }
                    Event::GoalProgress(p) => {
                        let tx = match p.kind {
                            GoalKind::Crawl => &crawl_tx,
                            GoalKind::Insert => &insert_tx,
                        };
                        let _ = tx.send(GoalEvent::Progress(p));
                    }
                    Event::GoalResult(r) => {
                        log.info(&format!(
                            "goal {} ended ({}): {}",
                            r.id,
                            if r.success { "success" } else { "no success" },
                            r.message
                        ));
                        let tx = match r.kind {
                            GoalKind::Crawl => &crawl_tx,
                            GoalKind::Insert => &insert_tx,
                        };
                        let _ = tx.send(GoalEvent::Result(r));
                    }
                }
            }
        });
    }
    spawn_local(run_action(
        Rc::new(crawl),
        ActionKind {
            label: "crawl",
            request: |g: &CrawlGoal| Request::Crawl {
                distance_m: g.distance_m,
                cycles: g.cycles,
            },
            feedback: |p, s| translate::crawl_feedback(p, s.stage.name()),
            result: translate::crawl_result,
        },
        handle.clone(),
        crawl_rx,
        log.clone(),
        goals.clone(),
    ));
    spawn_local(run_action(
        Rc::new(insert),
        ActionKind {
            label: "insert",
            request: |g: &InsertGoal| Request::Insert {
                hole_angle_rad: g.hole_angle_rad,
                tolerance_rad: g.tolerance_rad,
            },
            feedback: |p, _| translate::insert_feedback(p),
            result: translate::insert_result,
        },
        handle,
        insert_rx,
        log.clone(),
        goals,
    ));
    log.info(&format!(
        "{} up on domain {}{}",
        node.fully_qualified_name(),
        opts.domain_id,
        if opts.localhost_only {
            " (loopback only)"
        } else {
            ""
        }
    ));
    Ok((node, sim_stamps))
}

fn unix_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}

/// Runs `f` at `hz` (missed ticks are skipped, not bunched).
fn every(hz: f64, mut f: impl FnMut() + 'static) {
    let period = Duration::from_secs_f64(1.0 / hz);
    spawn_local(async move {
        let mut iv = tokio::time::interval(period);
        iv.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
        loop {
            iv.tick().await;
            f();
        }
    });
}

fn action_qos() -> ActionServerQosPolicies {
    let volatile = QosProfile::publisher_default()
        .durability(Durability::Volatile)
        .history(History::KeepLast { depth: 10 });
    ActionServerQosPolicies {
        goal_service: volatile.clone(),
        result_service: volatile.clone(),
        cancel_service: volatile.clone(),
        feedback_publisher: volatile,
        // ROS 2 action clients ask for TransientLocal on status.
        status_publisher: QosProfile::publisher_default()
            .durability(Durability::TransientLocal)
            .history(History::KeepLast { depth: 1 }),
    }
}

enum GoalEvent {
    Progress(GoalProgress),
    Result(GoalResult),
}

/// What differs between the two actions.
struct ActionKind<G, R, F> {
    label: &'static str,
    request: fn(&G) -> Request,
    feedback: fn(&GoalProgress, &Snapshot) -> F,
    result: fn(&GoalResult) -> R,
}

type Executing<G> = ros2_client::action::ExecutingGoalHandle<Wire<G>>;

/// One action server: goals go to the loop (which refuses a second goal or one it cannot
/// run, and the refusal's reason goes to `/rosout`: a goal response has no field for it),
/// progress becomes feedback, the loop's result the action result; cancel asks the loop to
/// end at a safe state.
async fn run_action<G, R, F>(
    server: Rc<AsyncActionServer<Wire<G>, Wire<R>, Wire<F>>>,
    kind: ActionKind<G, R, F>,
    h: Handle,
    mut events: UnboundedReceiver<GoalEvent>,
    log: Log,
    goals: Rc<RosGoals>,
) where
    Wire<G>: Message + Clone + 'static,
    Wire<R>: Message + Clone + 'static,
    Wire<F>: Message + 'static,
{
    let mut current: Option<(Executing<G>, u64)> = None;
    loop {
        tokio::select! {
            goal = server.receive_new_goal() => {
                let Ok(new) = goal else {
                    log.warn(&format!("{}: a goal request could not be read", kind.label));
                    continue;
                };
                let Some(Wire(g)) = server.get_new_goal(new.clone()) else { continue };
                let reply = ask(&h, (kind.request)(&g)).await;
                let id = match (reply.ok, reply.goal_id) {
                    (true, Some(id)) => id,
                    _ => {
                        log.warn(&format!("{} goal rejected: {}", kind.label, reply.message));
                        let _ = server.reject_goal(new).await;
                        continue;
                    }
                };
                let started = match server.accept_goal(new).await {
                    Ok(a) => server.start_executing_goal(a).await.ok(),
                    Err(_) => None,
                };
                match started {
                    Some(e) => {
                        // Feedback at once (the goal as the loop has it now), so a client
                        // sees the goal running before its first stage ends.
                        let snap = h.snapshot();
                        if let Some(p) = snap.goal.filter(|p| p.id == id) {
                            let fb = (kind.feedback)(&p, &snap);
                            let _ = server.publish_feedback(e.clone(), Wire(fb)).await;
                        }
                        current = Some((e, id));
                        goals.running.set(Some(id));
                    }
                    None => {
                        // The client is gone: do not leave the worm running unattended.
                        let _ = ask(&h, Request::CancelGoal).await;
                        log.warn(&format!("{} goal {id}: could not be accepted on ROS; cancelled", kind.label));
                    }
                }
            }
            cancel = server.receive_cancel_request() => {
                let Ok(c) = cancel else { continue };
                let mine = current
                    .as_ref()
                    .map(|(e, _)| e.goal_id())
                    .filter(|g| c.contains_goal(g));
                let accepted = match mine {
                    Some(g) => {
                        let r = ask(&h, Request::CancelGoal).await;
                        if !r.ok {
                            log.warn(&format!("{} cancel refused: {}", kind.label, r.message));
                        }
                        r.ok.then_some(g)
                    }
                    None => None,
                };
                let _ = server.respond_to_cancel_requests(&c, accepted.into_iter()).await;
            }
            Some(ev) = events.recv() => match ev {
                GoalEvent::Progress(p) => {
                    if let Some((e, id)) = &current
                        && *id == p.id
                    {
                        let fb = (kind.feedback)(&p, &h.snapshot());
                        let _ = server.publish_feedback(e.clone(), Wire(fb)).await;
                    }
                }
                GoalEvent::Result(r) => {
                    if let Some((e, _)) = current.take_if(|(_, id)| *id == r.id) {
                        if goals.running.get() == Some(r.id) {
                            goals.running.set(None);
                        }
                        let status = if r.success {
                            GoalEndStatus::Succeeded
                        } else if r.canceled {
                            GoalEndStatus::Canceled
                        } else {
                            GoalEndStatus::Aborted
                        };
                        let result = (kind.result)(&r);
                        let srv = server.clone();
                        let label = kind.label;
                        // The result goes out when the client asks for it; meanwhile new
                        // goals are served.
                        spawn_local(async move {
                            let sent = tokio::time::timeout(
                                RESULT_WAIT,
                                srv.send_result_response(e, status, Wire(result)),
                            )
                            .await;
                            if !matches!(sent, Ok(Ok(()))) {
                                tracing::warn!("{label} goal {}: result not delivered", r.id);
                            }
                        });
                    }
                }
            },
        }
    }
}
