//! The Maritime Anomaly Detection Benchmark server (the paper's "web server ... where
//! researchers can upload their predictions, which will be evaluated on the server
//! side"): register a method, upload a predictions file (`mroi eval --dump-rois`'s
//! JSON lines), and read its scores on a leaderboard, computed by the same code as
//! `mroi eval --predictions` against annotations that are never served.
//!
//! Pages: `/` (leaderboard), `/register`, `/upload`, `/methods/{id}`,
//! `/submissions/{id}`. JSON: `GET /api/benchmark`, `GET /api/leaderboard`,
//! `GET|POST /api/methods`, `PATCH /api/methods/{id}`, `POST /api/methods/{id}/token`,
//! `POST /api/methods/{id}/submissions` (the file as the body),
//! `GET /api/submissions/{id}`, and the operator's `POST /api/admin/publish` and
//! `POST /api/admin/methods/{id}/token`.
//!
//! A method belongs to whoever registered it: registration returns a token once, and
//! every write to the method (uploads, its description, a new token) needs it as
//! `Authorization: Bearer TOKEN`. Uploads are checked line by line before anything is
//! stored (a 4xx names the line), held to the submission policy (so many scored
//! uploads per method in any 24 hours and in total), stored in one transaction, and
//! scored by a worker task on the public and the private part of the frames
//! ([`split`]); the private part's scores are served only once the operator publishes
//! them.

pub mod db;
pub mod limit;
pub mod log;
mod pages;
pub mod split;
pub mod token;
mod worker;

use axum::extract::{ConnectInfo, DefaultBodyLimit, Multipart, Path, Request, State};
use axum::http::{header, HeaderMap, HeaderValue, Method as HttpMethod, StatusCode};
use axum::middleware::Next;
use axum::response::{Html, IntoResponse, Redirect, Response};
use axum::routing::{get, post};
use axum::{Extension, Form, Json, Router};
use db::{Method, StoreError, Submission};
use mroi_tools::predictions::{Benchmark, InputError};
use split::Split;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

/// How the server runs.
#[derive(Clone, Debug)]
pub struct Settings {
    /// Folders of annotations (SeaDronesSee/COCO `annotations.json`, or `mroi synth`
    /// clips); read at start, never served.
    pub annotations: Vec<PathBuf>,
    /// `sqlite://FILE` (created if missing) or `postgres://...`.
    pub database_url: String,
    /// Frames at the start of each sequence that are not scored.
    pub warmup: usize,
    /// Largest predictions file accepted, bytes.
    pub max_upload_bytes: usize,
    /// Registrations and uploads a client may make per minute.
    pub writes_per_minute: f64,
    /// ... and at once.
    pub write_burst: f64,
    /// Scored submissions a method may make in any 24 hours (0: no limit).
    pub submissions_per_day: u32,
    /// ... and in all (0: no limit).
    pub submissions_total: u32,
    /// The seed of the public/private split ([`split`]).
    pub split_seed: u64,
    /// Consecutive scored frames of a sequence that go to the same part.
    pub split_block_frames: usize,
    /// The share of the blocks that is private (rounded down to whole blocks).
    pub private_share: f64,
    /// Publish the private part's scores at start (kept in the database: publishing
    /// cannot be undone by a restart).
    pub publish_private: bool,
    /// The operator's token for the admin routes (`None`: no admin routes).
    pub admin_token: Option<String>,
    /// Where the structured log goes (standard error by default).
    pub log: log::Log,
}

impl Settings {
    /// The defaults for `annotations` and `database_url`: warm-up 4 frames (the
    /// project's protocol), 64 MiB uploads, 30 writes a minute with bursts of 30, 5
    /// scored submissions per method in any 24 hours and 100 in all, half of the blocks
    /// of 50 frames private (seed 0), no admin token, the log to standard error.
    pub fn new(annotations: Vec<PathBuf>, database_url: &str) -> Self {
        Self {
            annotations,
            database_url: database_url.into(),
            warmup: 4,
            max_upload_bytes: 64 << 20,
            writes_per_minute: 30.0,
            write_burst: 30.0,
            submissions_per_day: 5,
            submissions_total: 100,
            split_seed: 0,
            split_block_frames: 50,
            private_share: 0.5,
            publish_private: false,
            admin_token: None,
            log: log::Log::default(),
        }
    }
}

/// What every handler shares.
struct Shared {
    store: db::Store,
    benchmark: Arc<Benchmark>,
    split: Arc<Split>,
    settings: Settings,
    limit: limit::RateLimit,
    queue: tokio::sync::mpsc::UnboundedSender<i64>,
    /// Whether the private part's scores are served.
    published: AtomicBool,
    /// Held from a submission's last quota check to its insert, so two uploads at once
    /// cannot both take a method's last place (one server process per database).
    submit_lock: tokio::sync::Mutex<()>,
    admin_sha256: Option<String>,
}

type AppState = Arc<Shared>;

/// The key of `server_state` that records the publication of the private part.
const PUBLISHED: &str = "private_published";

impl Shared {
    /// A submission as the server serves it: without its private part's scores until
    /// they are published.
    fn view(&self, mut submission: Submission) -> Submission {
        if !self.published() {
            submission.private_results = None;
        }
        submission
    }

    fn published(&self) -> bool {
        self.published.load(Ordering::Acquire)
    }
}

/// The server, ready to serve: its database open, its annotations loaded, its worker
/// started.
pub struct Server {
    router: Router,
    store: db::Store,
}

impl Server {
    /// Loads the annotations, opens the database (bringing its schema up to date),
    /// starts the worker (and hands it the submissions a previous run left queued).
    pub async fn start(settings: Settings) -> Result<Self, String> {
        let paths = settings.annotations.clone();
        let warmup = settings.warmup;
        let benchmark = tokio::task::spawn_blocking(move || {
            let datasets = paths
                .iter()
                .map(|p| mroi_tools::dataset::Dataset::load(p))
                .collect::<Result<Vec<_>, _>>()?;
            Benchmark::new(&datasets, warmup)
        })
        .await
        .map_err(|e| e.to_string())??;
        let split = Arc::new(Split::new(
            &benchmark,
            settings.split_seed,
            settings.split_block_frames,
            settings.private_share,
        ));
        let benchmark = Arc::new(benchmark);
        let store = db::Store::open(&settings.database_url).await?;
        if settings.publish_private {
            store
                .set_state(PUBLISHED, "true")
                .await
                .map_err(|e| e.to_string())?;
        }
        let published = store
            .state(PUBLISHED)
            .await
            .map_err(|e| e.to_string())?
            .as_deref()
            == Some("true");
        let queue = worker::start(
            store.clone(),
            benchmark.clone(),
            split.clone(),
            settings.log.clone(),
        );
        for id in store.queued().await.map_err(|e| e.to_string())? {
            let _ = queue.send(id);
        }
        let shared = Arc::new(Shared {
            store: store.clone(),
            benchmark,
            split,
            limit: limit::RateLimit::new(settings.writes_per_minute, settings.write_burst),
            queue,
            published: AtomicBool::new(published),
            submit_lock: tokio::sync::Mutex::new(()),
            admin_sha256: settings.admin_token.as_deref().map(token::digest),
            settings,
        });
        // Multipart framing and the form's other fields on top of the file.
        let body_limit = shared.settings.max_upload_bytes + (64 << 10);
        let router = Router::new()
            .route("/", get(leaderboard_page))
            .route("/register", get(register_page).post(register_form))
            .route("/upload", get(upload_page).post(upload_form))
            .route("/methods/{id}", get(method_page))
            .route("/submissions/{id}", get(submission_page))
            .route("/api/benchmark", get(benchmark_json))
            .route("/api/leaderboard", get(leaderboard_json))
            .route("/api/methods", get(methods_json).post(register_json))
            .route("/api/methods/{id}", axum::routing::patch(describe_json))
            .route("/api/methods/{id}/token", post(rotate_json))
            .route("/api/methods/{id}/submissions", post(upload_json))
            .route("/api/submissions/{id}", get(submission_json))
            .route("/api/admin/publish", post(publish_json))
            .route("/api/admin/methods/{id}/token", post(issue_json))
            .layer(axum::middleware::from_fn_with_state(
                shared.clone(),
                limit_writes,
            ))
            .layer(axum::middleware::from_fn_with_state(
                shared.clone(),
                log_writes,
            ))
            .layer(DefaultBodyLimit::max(body_limit))
            .with_state(shared);
        Ok(Self { router, store })
    }

    /// The database, for tests that look at what was stored.
    pub fn store(&self) -> &db::Store {
        &self.store
    }

    /// Serves on `listener` until `shutdown` completes.
    pub async fn serve(
        self,
        listener: tokio::net::TcpListener,
        shutdown: impl std::future::Future<Output = ()> + Send + 'static,
    ) -> std::io::Result<()> {
        axum::serve(
            listener,
            self.router
                .into_make_service_with_connect_info::<SocketAddr>(),
        )
        .with_graceful_shutdown(shutdown)
        .await
    }
}

/// What the structured log records of a write beyond its route and status: the method
/// and submission concerned, and the refusal's message (a response extension set by
/// the handlers, read by [`log_writes`]).
#[derive(Clone, Debug, Default)]
struct Logged {
    method: Option<i64>,
    submission: Option<i64>,
    error: Option<String>,
}

/// An error answer: a status and a message (and the file's line where one is at
/// fault), as JSON for the API and as a page for the forms.
#[derive(Debug)]
struct Failure {
    status: StatusCode,
    message: String,
    line: Option<usize>,
    retry_after: Option<u64>,
    html: bool,
    /// Answer with `WWW-Authenticate: Bearer` (a 401).
    challenge: bool,
    method: Option<i64>,
}

impl Failure {
    fn new(status: StatusCode, message: impl Into<String>) -> Self {
        Self {
            status,
            message: message.into(),
            line: None,
            retry_after: None,
            html: false,
            challenge: false,
            method: None,
        }
    }

    fn input(error: InputError) -> Self {
        Self {
            line: error.line,
            ..Self::new(StatusCode::UNPROCESSABLE_ENTITY, error.to_string())
        }
    }

    fn not_found(what: &str) -> Self {
        Self::new(StatusCode::NOT_FOUND, format!("no such {what}"))
    }

    fn unauthorized(message: impl Into<String>) -> Self {
        Self {
            challenge: true,
            ..Self::new(StatusCode::UNAUTHORIZED, message)
        }
    }

    fn into_html(mut self) -> Self {
        self.html = true;
        self
    }

    fn for_method(mut self, id: i64) -> Self {
        self.method = Some(id);
        self
    }
}

impl From<StoreError> for Failure {
    fn from(error: StoreError) -> Self {
        Self::new(StatusCode::INTERNAL_SERVER_ERROR, error.to_string())
    }
}

impl IntoResponse for Failure {
    fn into_response(self) -> Response {
        let mut response = if self.html {
            (self.status, Html(pages::error(self.status, &self.message))).into_response()
        } else {
            (
                self.status,
                Json(serde_json::json!({"error": self.message, "line": self.line})),
            )
                .into_response()
        };
        if let Some(seconds) = self.retry_after {
            if let Ok(value) = HeaderValue::from_str(&seconds.to_string()) {
                response.headers_mut().insert(header::RETRY_AFTER, value);
            }
        }
        if self.challenge {
            response.headers_mut().insert(
                header::WWW_AUTHENTICATE,
                HeaderValue::from_static("Bearer realm=\"mroi-benchmark\""),
            );
        }
        response.extensions_mut().insert(Logged {
            method: self.method,
            submission: None,
            error: Some(self.message),
        });
        response
    }
}

/// A request that may change what is stored: every one but GET and HEAD (logged and
/// rate-limited).
fn is_write(method: &HttpMethod) -> bool {
    method != HttpMethod::GET && method != HttpMethod::HEAD
}

/// One JSON line per write (every request that is not GET or HEAD), refused ones too:
/// client, route, status, method and submission where known, the refusal's message,
/// and the time taken.
async fn log_writes(
    State(state): State<AppState>,
    ConnectInfo(client): ConnectInfo<SocketAddr>,
    request: Request,
    next: Next,
) -> Response {
    if !is_write(request.method()) {
        return next.run(request).await;
    }
    let route = format!("{} {}", request.method(), request.uri().path());
    let start = std::time::Instant::now();
    let response = next.run(request).await;
    let logged = response
        .extensions()
        .get::<Logged>()
        .cloned()
        .unwrap_or_default();
    state.settings.log.write(&serde_json::json!({
        "event": "write",
        "client": client.ip().to_string(),
        "request": route,
        "status": response.status().as_u16(),
        "method": logged.method,
        "submission": logged.submission,
        "error": logged.error,
        "ms": (start.elapsed().as_secs_f64() * 1e4).round() / 10.0,
    }));
    response
}

/// The rate limit on registrations and uploads (requests that are not GET).
async fn limit_writes(
    State(state): State<AppState>,
    ConnectInfo(client): ConnectInfo<SocketAddr>,
    request: Request,
    next: Next,
) -> Response {
    if is_write(request.method()) {
        if let Err(wait) = state.limit.take(client.ip()) {
            let html = !request.uri().path().starts_with("/api/");
            let mut failure = Failure::new(
                StatusCode::TOO_MANY_REQUESTS,
                format!(
                    "too many uploads and registrations from {}: at most {} a minute; try again in {:.0} s",
                    client.ip(),
                    state.settings.writes_per_minute,
                    wait.ceil()
                ),
            );
            failure.retry_after = Some(wait.ceil().min(86_400.0) as u64);
            failure.html = html;
            return failure.into_response();
        }
    }
    next.run(request).await
}

#[derive(serde::Deserialize)]
struct Registration {
    name: String,
    #[serde(default)]
    description: String,
}

#[derive(serde::Deserialize)]
struct Description {
    description: String,
}

/// A method and the token that registration (or a rotation) made for it: the only
/// answer that holds the token.
#[derive(serde::Serialize)]
struct WithToken {
    #[serde(flatten)]
    method: Method,
    token: String,
}

fn check_description(description: &str) -> Result<(), Failure> {
    if description.chars().count() > 2000 {
        return Err(Failure::new(
            StatusCode::UNPROCESSABLE_ENTITY,
            "a description is at most 2000 characters",
        ));
    }
    Ok(())
}

fn new_token() -> Result<String, Failure> {
    token::generate().map_err(|e| Failure::new(StatusCode::INTERNAL_SERVER_ERROR, e))
}

/// Checks and stores a registration; returns the method with its new token.
async fn register(state: &Shared, registration: &Registration) -> Result<WithToken, Failure> {
    let name = registration.name.trim();
    if name.is_empty() || name.chars().count() > 64 || name.chars().any(char::is_control) {
        return Err(Failure::new(
            StatusCode::UNPROCESSABLE_ENTITY,
            "a method's name is 1 to 64 characters without control characters",
        ));
    }
    check_description(&registration.description)?;
    let token = new_token()?;
    match state
        .store
        .add_method(
            name,
            registration.description.trim(),
            &token::digest(&token),
        )
        .await
    {
        Err(StoreError::Conflict) => Err(Failure::new(
            StatusCode::CONFLICT,
            format!("a method named {name:?} is already registered"),
        )),
        other => Ok(WithToken {
            method: other?,
            token,
        }),
    }
}

/// The token of `Authorization: Bearer TOKEN`, if the request has one.
fn bearer(headers: &HeaderMap) -> Option<String> {
    let value = headers.get(header::AUTHORIZATION)?.to_str().ok()?.trim();
    let (scheme, token) = value.split_once(' ')?;
    let token = token.trim();
    (scheme.eq_ignore_ascii_case("bearer") && !token.is_empty()).then(|| token.to_string())
}

/// The method `method_id` if `token` is its token: 404 without the method, 401
/// without a token, 403 with a token that is not the method's.
async fn owner(state: &Shared, method_id: i64, token: Option<&str>) -> Result<Method, Failure> {
    let owned = state
        .store
        .owned(method_id)
        .await?
        .ok_or_else(|| Failure::not_found("method"))?;
    let name = &owned.method.name;
    let Some(token) = token.map(str::trim).filter(|t| !t.is_empty()) else {
        return Err(Failure::unauthorized(format!(
            "a write to {name:?} needs its token (the one registration returned), as \
             `Authorization: Bearer TOKEN` or the form's token field"
        ))
        .for_method(method_id));
    };
    match &owned.token_sha256 {
        Some(stored) if token::matches(token, stored) => Ok(owned.method),
        Some(_) => Err(Failure::new(
            StatusCode::FORBIDDEN,
            format!("that token is not the token of {name:?}"),
        )
        .for_method(method_id)),
        None => Err(Failure::new(
            StatusCode::FORBIDDEN,
            format!(
                "{name:?} was registered before tokens and has none yet: the server's operator \
                 issues one (POST /api/admin/methods/{method_id}/token)"
            ),
        )
        .for_method(method_id)),
    }
}

/// The operator's routes: 403 where the server has no admin token, 401 without a
/// token, 403 with another.
fn admin(state: &Shared, headers: &HeaderMap) -> Result<(), Failure> {
    let Some(stored) = &state.admin_sha256 else {
        return Err(Failure::new(
            StatusCode::FORBIDDEN,
            "this server has no admin token (start it with --admin-token-file FILE)",
        ));
    };
    let Some(token) = bearer(headers) else {
        return Err(Failure::unauthorized(
            "the admin routes need the admin token as `Authorization: Bearer TOKEN`",
        ));
    };
    if token::matches(&token, stored) {
        Ok(())
    } else {
        Err(Failure::new(
            StatusCode::FORBIDDEN,
            "that token is not the admin token",
        ))
    }
}

/// The submission policy: 429 when `method` has made its scored submissions of the
/// last 24 hours (with when the next is possible), 403 when it has made all it may.
async fn quota(state: &Shared, method: &Method) -> Result<(), Failure> {
    let times = state.store.counted_submissions(method.id).await?;
    let (per_day, total) = (
        state.settings.submissions_per_day as usize,
        state.settings.submissions_total as usize,
    );
    if total > 0 && times.len() >= total {
        return Err(Failure::new(
            StatusCode::FORBIDDEN,
            format!(
                "{:?} has made {} scored submissions, the most this server takes from one method",
                method.name,
                times.len()
            ),
        )
        .for_method(method.id));
    }
    let now = db::seconds_now();
    let recent: Vec<i64> = times.into_iter().filter(|&t| t > now - 86_400).collect();
    if per_day > 0 && recent.len() >= per_day {
        // Possible again once enough of the last day's submissions are a day old.
        let next = recent[recent.len() - per_day] + 86_400;
        let wait = (next - now).max(1);
        let mut failure = Failure::new(
            StatusCode::TOO_MANY_REQUESTS,
            format!(
                "{:?} has made {} scored submissions in the last 24 hours, the most this server \
                 takes ({per_day} in any 24 hours); the next is possible at {} (in {wait} s)",
                method.name,
                recent.len(),
                pages::date_seconds(next)
            ),
        )
        .for_method(method.id);
        failure.retry_after = Some(wait as u64);
        return Err(failure);
    }
    Ok(())
}

/// Checks a file (off the request threads: a large file takes a while to parse) and
/// stores it as a queued submission of `method` (whose token was checked).
async fn submit(state: &Shared, method: &Method, body: Vec<u8>) -> Result<Submission, Failure> {
    if body.len() > state.settings.max_upload_bytes {
        return Err(too_large(state));
    }
    let text = String::from_utf8(body).map_err(|e| {
        Failure::new(
            StatusCode::UNPROCESSABLE_ENTITY,
            format!("the file is not UTF-8 text: {e}"),
        )
    })?;
    let benchmark = state.benchmark.clone();
    let (text, lines, sha256) = tokio::task::spawn_blocking(move || {
        let predictions = mroi_tools::predictions::parse(&text)?;
        benchmark.check(&predictions)?;
        let sha256 = token::sha256_hex(text.as_bytes());
        Ok::<_, InputError>((text, predictions.frames.len() as i64, sha256))
    })
    .await
    .map_err(|e| Failure::new(StatusCode::INTERNAL_SERVER_ERROR, e.to_string()))?
    .map_err(Failure::input)?;
    let duplicate = |id: i64| {
        Failure::new(
            StatusCode::CONFLICT,
            format!(
                "this file was already submitted for {:?} as submission {id}",
                method.name
            ),
        )
    };
    if let Some(id) = state.store.find_file(method.id, &sha256).await? {
        return Err(duplicate(id));
    }
    // The quota is checked here, after the file, so that an upload costs the database
    // no more queries than it did before the policy; a file refused for its content
    // (4xx above) is not stored whatever the quota says.
    let stored = {
        let _one_at_a_time = state.submit_lock.lock().await;
        quota(state, method).await?;
        match state
            .store
            .add_submission(method.id, &sha256, lines, &text)
            .await
        {
            // Two uploads of one file at once: the second finds the first's row.
            Err(StoreError::Conflict) => {
                let id = state
                    .store
                    .find_file(method.id, &sha256)
                    .await?
                    .unwrap_or(0);
                return Err(duplicate(id));
            }
            other => other?,
        }
    };
    let _ = state.queue.send(stored.id);
    Ok(Submission {
        id: stored.id,
        method_id: method.id,
        method: method.name.clone(),
        sha256,
        lines,
        status: db::Status::Queued,
        results: None,
        private_results: None,
        error: None,
        created: stored.created,
    })
}

fn too_large(state: &Shared) -> Failure {
    Failure::new(
        StatusCode::PAYLOAD_TOO_LARGE,
        format!(
            "the file is larger than this server accepts ({} bytes)",
            state.settings.max_upload_bytes
        ),
    )
}

/// The leaderboard: each method's latest scored submission, by AR, then R@2, then R@1
/// (the shares a thin link lives on), of the part it ranks by.
async fn leaderboard(state: &Shared) -> Result<Vec<Submission>, Failure> {
    let mut latest: Vec<Submission> = Vec::new();
    for submission in state.store.submissions(None).await? {
        if submission.results.is_some()
            && !latest.iter().any(|s| s.method_id == submission.method_id)
        {
            latest.push(state.view(submission));
        }
    }
    let parts = part_summary(state);
    let key = |s: &Submission| {
        let results = parts.ranked(s);
        let value = |name: &str| results.and_then(|r| r[name].as_f64()).unwrap_or(0.0);
        (value("AR"), value("R@2"), value("R@1"))
    };
    latest.sort_by(|a, b| {
        key(b)
            .partial_cmp(&key(a))
            .unwrap_or(std::cmp::Ordering::Equal)
    });
    Ok(latest)
}

/// What the pages say about the split and the part the leaderboard ranks by.
fn part_summary(state: &Shared) -> pages::Parts {
    pages::Parts {
        public_frames: state.split.public_frames,
        public_objects: state.split.public_objects,
        private_frames: state.split.private_frames,
        private_objects: state.split.private_objects,
        published: state.published(),
    }
}

fn parse_id(text: &str, what: &str) -> Result<i64, Failure> {
    text.parse().map_err(|_| {
        Failure::new(
            StatusCode::BAD_REQUEST,
            format!("{text:?} is not a {what} id"),
        )
    })
}

async fn leaderboard_page(State(state): State<AppState>) -> Result<Html<String>, Failure> {
    let rows = leaderboard(&state).await.map_err(Failure::into_html)?;
    Ok(Html(pages::leaderboard(
        &rows,
        &state.benchmark,
        &part_summary(&state),
    )))
}

async fn register_page() -> Html<String> {
    Html(pages::register())
}

/// The registration form: the method's page, with its token shown this once.
async fn register_form(
    State(state): State<AppState>,
    Form(registration): Form<Registration>,
) -> Result<(Extension<Logged>, Html<String>), Failure> {
    let registered = register(&state, &registration)
        .await
        .map_err(Failure::into_html)?;
    let logged = Logged {
        method: Some(registered.method.id),
        ..Logged::default()
    };
    Ok((
        Extension(logged),
        Html(pages::method(
            &registered.method,
            &[],
            Some(&registered.token),
            state.published(),
        )),
    ))
}

async fn upload_page(State(state): State<AppState>) -> Result<Html<String>, Failure> {
    let methods = state
        .store
        .methods()
        .await
        .map_err(|e| Failure::from(e).into_html())?;
    Ok(Html(pages::upload(&methods, &state.settings)))
}

/// The upload form: fields `method` (an id), `token` and `predictions` (the file).
async fn upload_form(
    State(state): State<AppState>,
    mut form: Multipart,
) -> Result<(Extension<Logged>, Redirect), Failure> {
    let mut method = None;
    let mut token = None;
    let mut file = None;
    let bad = |e: axum::extract::multipart::MultipartError| {
        if e.status() == StatusCode::PAYLOAD_TOO_LARGE {
            too_large(&state).into_html()
        } else {
            Failure::new(
                StatusCode::BAD_REQUEST,
                format!("the form did not arrive whole: {e}"),
            )
            .into_html()
        }
    };
    while let Some(field) = form.next_field().await.map_err(bad)? {
        match field.name() {
            Some("method") => method = Some(field.text().await.map_err(bad)?),
            Some("token") => token = Some(field.text().await.map_err(bad)?),
            Some("predictions") => file = Some(field.bytes().await.map_err(bad)?.to_vec()),
            _ => {}
        }
    }
    let method =
        parse_id(method.as_deref().unwrap_or("").trim(), "method").map_err(Failure::into_html)?;
    let owner = owner(&state, method, token.as_deref())
        .await
        .map_err(Failure::into_html)?;
    let file = file.filter(|f| !f.is_empty()).ok_or_else(|| {
        Failure::new(StatusCode::BAD_REQUEST, "choose a predictions file")
            .into_html()
            .for_method(method)
    })?;
    let submission = submit(&state, &owner, file)
        .await
        .map_err(|f| f.into_html().for_method(method))?;
    let logged = Logged {
        method: Some(method),
        submission: Some(submission.id),
        error: None,
    };
    Ok((
        Extension(logged),
        Redirect::to(&format!("/submissions/{}", submission.id)),
    ))
}

async fn method_page(
    State(state): State<AppState>,
    Path(id): Path<String>,
) -> Result<Html<String>, Failure> {
    let id = parse_id(&id, "method").map_err(Failure::into_html)?;
    let method = state
        .store
        .method(id)
        .await
        .map_err(|e| Failure::from(e).into_html())?
        .ok_or_else(|| Failure::not_found("method").into_html())?;
    let submissions: Vec<Submission> = state
        .store
        .submissions(Some(id))
        .await
        .map_err(|e| Failure::from(e).into_html())?
        .into_iter()
        .map(|s| state.view(s))
        .collect();
    Ok(Html(pages::method(
        &method,
        &submissions,
        None,
        state.published(),
    )))
}

async fn submission_page(
    State(state): State<AppState>,
    Path(id): Path<String>,
) -> Result<Html<String>, Failure> {
    let id = parse_id(&id, "submission").map_err(Failure::into_html)?;
    let submission = state
        .store
        .submission(id)
        .await
        .map_err(|e| Failure::from(e).into_html())?
        .ok_or_else(|| Failure::not_found("submission").into_html())?;
    Ok(Html(pages::submission(
        &state.view(submission),
        &part_summary(&state),
    )))
}

async fn benchmark_json(State(state): State<AppState>) -> Json<serde_json::Value> {
    let b = &state.benchmark;
    let split = &state.split;
    let published = state.published();
    Json(serde_json::json!({
        "sequences": b.sequences.len(),
        "frames_scored": b.scored_frames(),
        "objects": b.objects(),
        "warmup": b.warmup,
        "max_upload_bytes": state.settings.max_upload_bytes,
        "max_rects_per_frame": mroi_tools::predictions::MAX_RECTS_PER_FRAME,
        "submissions_per_day": state.settings.submissions_per_day,
        "submissions_total": state.settings.submissions_total,
        "public": {"frames": split.public_frames, "objects": split.public_objects},
        "private": {"frames": split.private_frames, "objects": split.private_objects},
        "private_published": published,
        "ranked_by": if part_summary(&state).ranked_by_private() { "private" } else { "public" },
    }))
}

async fn leaderboard_json(State(state): State<AppState>) -> Result<Json<Vec<Submission>>, Failure> {
    Ok(Json(leaderboard(&state).await?))
}

async fn methods_json(State(state): State<AppState>) -> Result<Json<Vec<Method>>, Failure> {
    Ok(Json(state.store.methods().await?))
}

async fn register_json(
    State(state): State<AppState>,
    body: Result<Json<Registration>, axum::extract::rejection::JsonRejection>,
) -> Result<(StatusCode, Extension<Logged>, Json<WithToken>), Failure> {
    let Json(registration) =
        body.map_err(|e| Failure::new(StatusCode::BAD_REQUEST, e.body_text()))?;
    let registered = register(&state, &registration).await?;
    let logged = Logged {
        method: Some(registered.method.id),
        ..Logged::default()
    };
    Ok((StatusCode::CREATED, Extension(logged), Json(registered)))
}

/// `PATCH /api/methods/{id}`: a new description (`{"description": ...}`), with the
/// method's token.
async fn describe_json(
    State(state): State<AppState>,
    Path(id): Path<String>,
    headers: HeaderMap,
    body: Result<Json<Description>, axum::extract::rejection::JsonRejection>,
) -> Result<(Extension<Logged>, Json<Method>), Failure> {
    let id = parse_id(&id, "method")?;
    let mut method = owner(&state, id, bearer(&headers).as_deref()).await?;
    let Json(change) =
        body.map_err(|e| Failure::new(StatusCode::BAD_REQUEST, e.body_text()).for_method(id))?;
    check_description(&change.description).map_err(|f| f.for_method(id))?;
    method.description = change.description.trim().to_string();
    state.store.set_description(id, &method.description).await?;
    let logged = Logged {
        method: Some(id),
        ..Logged::default()
    };
    Ok((Extension(logged), Json(method)))
}

/// `POST /api/methods/{id}/token`: a new token for the method, with its current one
/// (which stops working).
async fn rotate_json(
    State(state): State<AppState>,
    Path(id): Path<String>,
    headers: HeaderMap,
) -> Result<(Extension<Logged>, Json<WithToken>), Failure> {
    let id = parse_id(&id, "method")?;
    let method = owner(&state, id, bearer(&headers).as_deref()).await?;
    replace_token(&state, method).await
}

/// `POST /api/admin/methods/{id}/token`: the operator issues a method a new token (one
/// registered before tokens, or whose owner lost theirs).
async fn issue_json(
    State(state): State<AppState>,
    Path(id): Path<String>,
    headers: HeaderMap,
) -> Result<(Extension<Logged>, Json<WithToken>), Failure> {
    let id = parse_id(&id, "method")?;
    admin(&state, &headers).map_err(|f| f.for_method(id))?;
    let method = state
        .store
        .method(id)
        .await?
        .ok_or_else(|| Failure::not_found("method"))?;
    replace_token(&state, method).await
}

async fn replace_token(
    state: &Shared,
    method: Method,
) -> Result<(Extension<Logged>, Json<WithToken>), Failure> {
    let token = new_token()?;
    state
        .store
        .set_token(method.id, &token::digest(&token))
        .await?;
    let logged = Logged {
        method: Some(method.id),
        ..Logged::default()
    };
    Ok((Extension(logged), Json(WithToken { method, token })))
}

/// `POST /api/admin/publish`: serves the private part's scores from now on (kept in
/// the database).
async fn publish_json(
    State(state): State<AppState>,
    headers: HeaderMap,
) -> Result<Json<serde_json::Value>, Failure> {
    admin(&state, &headers)?;
    state.store.set_state(PUBLISHED, "true").await?;
    state.published.store(true, Ordering::Release);
    Ok(Json(serde_json::json!({"private_published": true})))
}

/// `POST /api/methods/{id}/submissions`: the body is the file; the method's token in
/// `Authorization`, checked before the body is read.
async fn upload_json(
    State(state): State<AppState>,
    Path(id): Path<String>,
    headers: HeaderMap,
    body: axum::body::Body,
) -> Result<(StatusCode, Extension<Logged>, Json<Submission>), Failure> {
    let id = parse_id(&id, "method")?;
    let method = owner(&state, id, bearer(&headers).as_deref()).await?;
    let bytes = axum::body::to_bytes(body, state.settings.max_upload_bytes)
        .await
        .map_err(|_| too_large(&state).for_method(id))?;
    let submission = submit(&state, &method, bytes.to_vec())
        .await
        .map_err(|f| f.for_method(id))?;
    let logged = Logged {
        method: Some(id),
        submission: Some(submission.id),
        error: None,
    };
    Ok((StatusCode::ACCEPTED, Extension(logged), Json(submission)))
}

async fn submission_json(
    State(state): State<AppState>,
    Path(id): Path<String>,
) -> Result<Json<Submission>, Failure> {
    let id = parse_id(&id, "submission")?;
    Ok(Json(
        state.view(
            state
                .store
                .submission(id)
                .await?
                .ok_or_else(|| Failure::not_found("submission"))?,
        ),
    ))
}
