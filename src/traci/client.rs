//! The typed client: one [`Client`] owns the connection (and, when it started SUMO, the
//! process). Commands are encoded into a [`Batch`]; many commands travel in one message and
//! SUMO answers them in order. The domain modules add typed methods on top.

use super::codec::{Reader, Value, Writer};
use super::connection::Connection;
use super::constants::status;
use super::error::{DecodeError, Result, TraciError};
use super::launcher::{LaunchOptions, SumoProcess};
use super::message::{put_command, read_command, read_status};

/// What the answer to one batched command looks like.
#[derive(Debug, Clone)]
enum Expect {
    /// Only a status (SET commands, filters, subscriptions handled elsewhere).
    Status { command: u8, object: Option<String> },
    /// A status, then `[command+0x10][var][string object][typed value]`.
    Get { command: u8, var: u8, object: String, decode: GetDecoder },
}

/// How the value of a GET response is decoded.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GetDecoder {
    /// A typed value.
    Typed,
    /// `vehicle.getNeighbors`: compound type, int32 n, then n untyped (string, double) pairs.
    NeighborList,
    /// `simulation.getCollisions`: compound type, int32 (not the item count), typed int n, then
    /// n x 9 typed items. Decoded as `Compound([Int(n), items...])`.
    Collisions,
}

/// Commands to send together in one message. Build it, then [`Client::run`] it.
#[derive(Debug, Default, Clone)]
pub struct Batch {
    bytes: Vec<u8>,
    expect: Vec<Expect>,
    scratch: Writer,
}

impl Batch {
    pub fn new() -> Self {
        Self::default()
    }
    /// Number of commands queued.
    pub fn len(&self) -> usize {
        self.expect.len()
    }
    pub fn is_empty(&self) -> bool {
        self.expect.is_empty()
    }
    pub fn clear(&mut self) {
        self.bytes.clear();
        self.expect.clear();
    }
    /// Queues a GET of `var` of `object` in the domain whose get command is `domain`, with
    /// optional typed parameters (already encoded).
    pub fn get(&mut self, domain: u8, var: u8, object: &str, params: &[u8]) -> &mut Self {
        self.get_with(domain, var, object, params, GetDecoder::Typed)
    }
    pub(crate) fn get_with(&mut self, domain: u8, var: u8, object: &str, params: &[u8], decode: GetDecoder) -> &mut Self {
        self.scratch.clear();
        self.scratch.u8(var).string(object);
        self.scratch.buf.extend_from_slice(params);
        put_command(&mut self.bytes, domain, self.scratch.as_bytes());
        self.expect.push(Expect::Get { command: domain, var, object: object.to_string(), decode });
        self
    }
    /// Queues a SET of `var` of `object` to the typed `value` (already encoded).
    pub fn set(&mut self, set_command: u8, var: u8, object: &str, value: &[u8]) -> &mut Self {
        self.scratch.clear();
        self.scratch.u8(var).string(object);
        self.scratch.buf.extend_from_slice(value);
        put_command(&mut self.bytes, set_command, self.scratch.as_bytes());
        self.expect.push(Expect::Status { command: set_command, object: Some(object.to_string()) });
        self
    }
    /// Queues any command whose answer is a status only.
    pub(crate) fn raw(&mut self, command: u8, content: &[u8]) -> &mut Self {
        put_command(&mut self.bytes, command, content);
        self.expect.push(Expect::Status { command, object: None });
        self
    }
}

/// Per-command answers of a batch: `Ok(Some(value))` for a GET, `Ok(None)` for a status-only
/// command, `Err(TraciError::Sumo{..})` where SUMO rejected that command.
pub type BatchReplies = Vec<Result<Option<Value>>>;

/// A TraCI client.
#[derive(Debug)]
pub struct Client {
    pub(crate) conn: Connection,
    pub(crate) process: Option<SumoProcess>,
    pub(crate) batch: Batch,
    pub(crate) w: Writer,
    /// Subscribe commands queued to travel with the next step (encoded) and their objects.
    pub(crate) pending: Vec<u8>,
    pub(crate) pending_objects: Vec<(u8, String, bool)>,
    closed: bool,
    /// What the launch's /proc peer check found (None: not launched here, or /proc could not tell).
    peer_is_own_process: Option<bool>,
}

/// Starts SUMO ([`super::launcher`]: free port, retries, stderr capture) and connects to it.
/// The returned client owns the process. SUMO accepts before it loads its inputs: a version
/// handshake surfaces load errors here, with SUMO's own message, instead of at the first step.
pub fn launch(opts: &LaunchOptions) -> Result<Client> {
    let (conn, process) = super::launcher::start(opts)?;
    let mut client = Client::with_process(conn, process);
    match client.version() {
        // The peer proves it is SUMO by its handshake, not by having the port.
        Ok(v) if v.api >= 1 && v.sumo.starts_with("SUMO") => {
            client.check_peer_is_own_process(opts)?;
            Ok(client)
        }
        Ok(v) => Err(TraciError::Launch {
            binary: opts.binary.display().to_string(),
            reason: format!("the peer does not answer like SUMO (api {}, '{}')", v.api, v.sumo),
            stderr_tail: Vec::new(),
        }),
        Err(TraciError::SumoExited { exit_code, stderr_tail }) => Err(TraciError::Launch {
            binary: opts.binary.display().to_string(),
            reason: format!("SUMO exited while loading (exit code {exit_code:?})"),
            stderr_tail,
        }),
        Err(e) => Err(e),
    }
}

/// Longest wait for a SUMO whose connection closed to report its exit status: a dead SUMO is an
/// error at most this long after its socket closed.
pub const SUMO_EXIT_WAIT: std::time::Duration = std::time::Duration::from_secs(1);

impl Client {
    /// A client over an existing connection (to a SUMO started elsewhere).
    pub fn from_connection(conn: Connection) -> Self {
        Self {
            conn,
            process: None,
            batch: Batch::new(),
            w: Writer::new(),
            pending: Vec::new(),
            pending_objects: Vec::new(),
            closed: false,
            peer_is_own_process: None,
        }
    }

    /// After the handshake: the server end of the connection belongs to the SUMO started here
    /// (see `launcher::peer_owned_by`; where /proc cannot tell, the handshake alone stands).
    fn check_peer_is_own_process(&mut self, opts: &LaunchOptions) -> Result<()> {
        let (Some(process), Some((client_port, server_port))) = (&self.process, self.conn.ports()) else { return Ok(()) };
        self.peer_is_own_process = super::launcher::peer_owned_by(process.pid(), client_port, server_port);
        match self.peer_is_own_process {
            Some(false) => Err(TraciError::Launch {
                binary: opts.binary.display().to_string(),
                reason: format!(
                    "the TraCI peer on port {server_port} is not the SUMO started here (pid {}): another process answered on that port",
                    process.pid()
                ),
                stderr_tail: process.stderr_tail(),
            }),
            _ => Ok(()),
        }
    }

    /// Whether the launch verified through /proc that the TraCI peer is the SUMO process it
    /// started (`Some(true)`); `None` for a client over a foreign connection or where /proc
    /// could not tell (then the handshake alone stands).
    pub fn peer_is_own_process(&self) -> Option<bool> {
        self.peer_is_own_process
    }

    pub(crate) fn with_process(conn: Connection, process: SumoProcess) -> Self {
        let mut c = Self::from_connection(conn);
        c.process = Some(process);
        c
    }

    /// The body of the last answer SUMO sent (after its 4-byte length): what the decoders saw.
    /// For recording real traffic (the fuzz corpus, `examples/record_traci_corpus.rs`).
    pub fn last_answer(&self) -> &[u8] {
        self.conn.last_body()
    }

    /// The SUMO process this client started, if any.
    pub fn process(&self) -> Option<&SumoProcess> {
        self.process.as_ref()
    }

    /// The SUMO process this client started, if any, mutably (to wait for or check its exit).
    pub fn process_mut(&mut self) -> Option<&mut SumoProcess> {
        self.process.as_mut()
    }

    /// Turns a closed connection into an error carrying SUMO's exit code and last output.
    pub(crate) fn enrich(&mut self, e: TraciError) -> TraciError {
        match e {
            TraciError::SumoExited { .. } | TraciError::Io { .. } => match &mut self.process {
                Some(p) => {
                    let exit_code = p.wait_exit(SUMO_EXIT_WAIT);
                    TraciError::SumoExited { exit_code, stderr_tail: p.stderr_tail() }
                }
                None => e,
            },
            other => other,
        }
    }

    /// Sends `commands` (encoded) and returns the response body, errors enriched.
    pub(crate) fn exchange(&mut self, commands: &[u8]) -> Result<Vec<u8>> {
        match self.conn.exchange(commands) {
            Ok(body) => Ok(body.to_vec()),
            Err(e) => Err(self.enrich(e)),
        }
    }

    /// Runs a batch: one message out, one message back, answers in order.
    pub fn run(&mut self, batch: &Batch) -> Result<BatchReplies> {
        let body = match self.conn.exchange(&batch.bytes) {
            Ok(b) => b,
            Err(e) => return Err(self.enrich(e)),
        };
        parse_batch_replies(body, &batch.expect)
    }

    /// One GET; the value as SUMO typed it.
    pub fn get(&mut self, domain: u8, var: u8, object: &str, params: &[u8]) -> Result<Value> {
        self.get_decoded(domain, var, object, params, GetDecoder::Typed)
    }

    pub(crate) fn get_decoded(&mut self, domain: u8, var: u8, object: &str, params: &[u8], decode: GetDecoder) -> Result<Value> {
        let mut batch = std::mem::take(&mut self.batch);
        batch.clear();
        batch.get_with(domain, var, object, params, decode);
        let res = self.run(&batch);
        self.batch = batch;
        single(res?)
    }

    /// One SET with an encoded typed value.
    pub fn set(&mut self, set_command: u8, var: u8, object: &str, value: &[u8]) -> Result<()> {
        let mut batch = std::mem::take(&mut self.batch);
        batch.clear();
        batch.set(set_command, var, object, value);
        let res = self.run(&batch);
        self.batch = batch;
        single(res?).map(|_| ())
    }

    /// One status-only command.
    pub(crate) fn raw(&mut self, command: u8, content: &[u8]) -> Result<()> {
        let mut batch = std::mem::take(&mut self.batch);
        batch.clear();
        batch.raw(command, content);
        let res = self.run(&batch);
        self.batch = batch;
        single(res?).map(|_| ())
    }

    /// Encodes a typed value with the client's scratch writer.
    pub(crate) fn encode(&mut self, f: impl FnOnce(&mut Writer)) -> Vec<u8> {
        self.w.clear();
        f(&mut self.w);
        self.w.as_bytes().to_vec()
    }

    pub(crate) fn mark_closed(&mut self) {
        self.closed = true;
    }
    /// The process id of the SUMO this client started (`None` when it connected to one).
    pub fn sumo_pid(&self) -> Option<u32> {
        self.process.as_ref().map(|p| p.pid())
    }
    pub(crate) fn is_closed(&self) -> bool {
        self.closed
    }
}

fn single(mut replies: BatchReplies) -> Result<Value> {
    match replies.pop() {
        Some(Ok(Some(v))) => Ok(v),
        Some(Ok(None)) => Ok(Value::Compound(Vec::new())),
        Some(Err(e)) => Err(e),
        None => Err(TraciError::Malformed(DecodeError { offset: 0, what: "empty answer".into() })),
    }
}

/// Checks a status against the command sent; `Err` for an error status.
pub(crate) fn check_status(r: &mut Reader<'_>, command: u8, object: Option<&str>) -> Result<std::result::Result<(), TraciError>> {
    let st = read_status(r)?;
    if st.command != command {
        return Err(TraciError::UnexpectedResponse { sent: command, received: st.command });
    }
    if st.result != status::OK {
        let message = if st.result == status::NOT_IMPLEMENTED && st.description.is_empty() { "not implemented".to_string() } else { st.description };
        return Ok(Err(TraciError::Sumo { command, object: object.map(str::to_string), message }));
    }
    Ok(Ok(()))
}

fn parse_batch_replies(body: &[u8], expect: &[Expect]) -> Result<BatchReplies> {
    let mut r = Reader::new(body);
    let mut out = Vec::with_capacity(expect.len());
    for e in expect {
        match e {
            Expect::Status { command, object } => {
                out.push(check_status(&mut r, *command, object.as_deref())?.map(|_| None));
            }
            Expect::Get { command, var, object, decode } => {
                if let Err(sumo_err) = check_status(&mut r, *command, Some(object))? {
                    out.push(Err(sumo_err));
                    continue;
                }
                out.push(Ok(Some(read_get_response(&mut r, *command, *var, object, *decode)?)));
            }
        }
    }
    r.finish("the last answer of the batch")?;
    Ok(out)
}

/// Decodes the whole answer body of one GET command (status, then the response command) as the
/// client does; for tests and fuzzing of the decoder.
pub fn decode_get_answer(body: &[u8], command: u8, var: u8, object: &str, decode: GetDecoder) -> Result<Value> {
    let expect = [Expect::Get { command, var, object: object.to_string(), decode }];
    single(parse_batch_replies(body, &expect)?)
}

fn read_get_response(r: &mut Reader<'_>, command: u8, var: u8, object: &str, decode: GetDecoder) -> Result<Value> {
    let at = r.offset();
    let (id, mut c) = read_command(r)?;
    if id != command.wrapping_add(0x10) {
        return Err(TraciError::UnexpectedResponse { sent: command, received: id });
    }
    let got_var = c.u8()?;
    let got_object = c.string()?;
    if got_var != var || got_object != object {
        return Err(TraciError::Malformed(DecodeError {
            offset: at,
            what: format!("answer for variable 0x{got_var:02x} of '{got_object}', asked 0x{var:02x} of '{object}'"),
        }));
    }
    let value = match decode {
        GetDecoder::Typed => c.value()?,
        GetDecoder::NeighborList => {
            c.expect_type(super::constants::types::COMPOUND)?;
            let n = c.i32()?;
            if n < 0 || n as usize * 12 > c.remaining() {
                return Err(TraciError::Malformed(c.error(format!("neighbour count {n} impossible"))));
            }
            let mut items = Vec::with_capacity(n as usize);
            for _ in 0..n {
                let id = c.string()?;
                let dist = c.f64()?;
                items.push(Value::Compound(vec![Value::String(id), Value::Double(dist)]));
            }
            Value::Compound(items)
        }
        GetDecoder::Collisions => {
            c.expect_type(super::constants::types::COMPOUND)?;
            let _declared = c.i32()?;
            let n = c.typed_int()?;
            if n < 0 || n as usize * 9 * 2 > c.remaining() {
                return Err(TraciError::Malformed(c.error(format!("collision count {n} impossible"))));
            }
            let mut items = Vec::with_capacity(1 + 9 * n as usize);
            items.push(Value::Int(n));
            for _ in 0..9 * n {
                items.push(c.value()?);
            }
            Value::Compound(items)
        }
    };
    c.finish("a GET answer")?;
    Ok(value)
}

/// Typed accessors for GET answers.
pub trait FromValue: Sized {
    const EXPECTED: &'static str;
    fn from_value(v: Value) -> Option<Self>;
}

impl FromValue for f64 {
    const EXPECTED: &'static str = "double";
    fn from_value(v: Value) -> Option<Self> {
        match v {
            Value::Double(x) => Some(x),
            _ => None,
        }
    }
}
impl FromValue for i32 {
    const EXPECTED: &'static str = "int";
    fn from_value(v: Value) -> Option<Self> {
        match v {
            Value::Int(x) => Some(x),
            _ => None,
        }
    }
}
impl FromValue for String {
    const EXPECTED: &'static str = "string";
    fn from_value(v: Value) -> Option<Self> {
        match v {
            Value::String(x) => Some(x),
            _ => None,
        }
    }
}
impl FromValue for Vec<String> {
    const EXPECTED: &'static str = "stringlist";
    fn from_value(v: Value) -> Option<Self> {
        match v {
            Value::StringList(x) => Some(x),
            _ => None,
        }
    }
}
impl FromValue for (f64, f64) {
    const EXPECTED: &'static str = "position2D";
    fn from_value(v: Value) -> Option<Self> {
        match v {
            Value::Position2D(x, y) => Some((x, y)),
            _ => None,
        }
    }
}

/// Converts a value, naming `what` when its type is wrong.
pub fn typed<T: FromValue>(v: Value, what: impl FnOnce() -> String) -> Result<T> {
    let found = v.kind();
    T::from_value(v).ok_or_else(|| TraciError::WrongType { what: what(), expected: T::EXPECTED, found })
}

impl Client {
    /// A typed GET.
    pub(crate) fn get_as<T: FromValue>(&mut self, domain: u8, var: u8, object: &str, params: &[u8]) -> Result<T> {
        let v = self.get(domain, var, object, params)?;
        typed(v, || format!("variable 0x{var:02x} of '{object}' (domain 0x{domain:02x})"))
    }

    /// The same typed GET of `var` for each of `objects`, in one round trip; the values in the
    /// objects' order. SUMO answers each command on its own: the first that fails (SUMO's error
    /// or a wrong type) is the error, as the GETs one by one would give.
    pub(crate) fn get_each<T: FromValue>(&mut self, domain: u8, var: u8, objects: &[impl AsRef<str>]) -> Result<Vec<T>> {
        if objects.is_empty() {
            return Ok(Vec::new());
        }
        let mut batch = std::mem::take(&mut self.batch);
        batch.clear();
        for object in objects {
            batch.get(domain, var, object.as_ref(), &[]);
        }
        let replies = self.run(&batch);
        self.batch = batch;
        replies?
            .into_iter()
            .zip(objects)
            .map(|(reply, object)| {
                let object = object.as_ref();
                let v = reply?.ok_or_else(|| TraciError::Malformed(DecodeError { offset: 0, what: format!("no value for '{object}'") }))?;
                typed(v, || format!("variable 0x{var:02x} of '{object}' (domain 0x{domain:02x})"))
            })
            .collect()
    }
}
