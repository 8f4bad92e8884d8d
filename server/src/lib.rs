//! The Maritime Anomaly Detection Benchmark server (the paper's "web server ... where
//! researchers can upload their predictions, which will be evaluated on the server
//! side"): register a method, upload a predictions file (`mroi eval --dump-rois`'s
//! JSON lines), and read its scores on a leaderboard, computed by the same code as
//! `mroi eval --predictions` against annotations that are never served.
//!
//! Pages: `/` (leaderboard), `/register`, `/upload`, `/methods/{id}`,
//! `/submissions/{id}`. JSON: `GET /api/benchmark`, `GET /api/leaderboard`,
//! `GET|POST /api/methods`, `POST /api/methods/{id}/submissions` (the file as the
//! body), `GET /api/submissions/{id}`. Uploads are checked line by line before anything
//! is stored (a 4xx names the line), stored in one transaction, and scored by a worker
//! task, so a large file never holds up the pages.

pub mod db;
pub mod limit;
mod pages;
mod worker;

use axum::extract::{ConnectInfo, DefaultBodyLimit, Multipart, Path, Request, State};
use axum::http::{header, HeaderValue, Method as HttpMethod, StatusCode};
use axum::middleware::Next;
use axum::response::{Html, IntoResponse, Redirect, Response};
use axum::routing::{get, post};
use axum::{Form, Json, Router};
use db::{Method, StoreError, Submission};
use mroi_tools::predictions::{Benchmark, InputError};
use sha2::Digest;
use std::net::SocketAddr;
use std::path::PathBuf;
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
}

impl Settings {
    /// The defaults for `annotations` and `database_url`: warm-up 4 frames (the
    /// project's protocol), 64 MiB uploads, 30 writes a minute with bursts of 30.
    pub fn new(annotations: Vec<PathBuf>, database_url: &str) -> Self {
        Self {
            annotations,
            database_url: database_url.into(),
            warmup: 4,
            max_upload_bytes: 64 << 20,
            writes_per_minute: 30.0,
            write_burst: 30.0,
        }
    }
}

/// What every handler shares.
struct Shared {
    store: db::Store,
    benchmark: Arc<Benchmark>,
    settings: Settings,
    limit: limit::RateLimit,
    queue: tokio::sync::mpsc::UnboundedSender<i64>,
}

type AppState = Arc<Shared>;

/// The server, ready to serve: its database open, its annotations loaded, its worker
/// started.
pub struct Server {
    router: Router,
    store: db::Store,
}

impl Server {
    /// Loads the annotations, opens the database, starts the worker (and hands it the
    /// submissions a previous run left queued).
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
        let benchmark = Arc::new(benchmark);
        let store = db::Store::open(&settings.database_url).await?;
        let queue = worker::start(store.clone(), benchmark.clone());
        for id in store.queued().await.map_err(|e| e.to_string())? {
            let _ = queue.send(id);
        }
        let shared = Arc::new(Shared {
            store: store.clone(),
            benchmark,
            limit: limit::RateLimit::new(settings.writes_per_minute, settings.write_burst),
            queue,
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
            .route("/api/methods/{id}/submissions", post(upload_json))
            .route("/api/submissions/{id}", get(submission_json))
            .layer(axum::middleware::from_fn_with_state(
                shared.clone(),
                limit_writes,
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

/// An error answer: a status and a message (and the file's line where one is at
/// fault), as JSON for the API and as a page for the forms.
#[derive(Debug)]
struct Failure {
    status: StatusCode,
    message: String,
    line: Option<usize>,
    retry_after: Option<u64>,
    html: bool,
}

impl Failure {
    fn new(status: StatusCode, message: impl Into<String>) -> Self {
        Self {
            status,
            message: message.into(),
            line: None,
            retry_after: None,
            html: false,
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

    fn into_html(mut self) -> Self {
        self.html = true;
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
        response
    }
}

/// The rate limit on registrations and uploads (requests that are not GET).
async fn limit_writes(
    State(state): State<AppState>,
    ConnectInfo(client): ConnectInfo<SocketAddr>,
    request: Request,
    next: Next,
) -> Response {
    if request.method() != HttpMethod::GET && request.method() != HttpMethod::HEAD {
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

/// Checks and stores a registration.
async fn register(state: &Shared, registration: &Registration) -> Result<Method, Failure> {
    let name = registration.name.trim();
    if name.is_empty() || name.chars().count() > 64 || name.chars().any(char::is_control) {
        return Err(Failure::new(
            StatusCode::UNPROCESSABLE_ENTITY,
            "a method's name is 1 to 64 characters without control characters",
        ));
    }
    if registration.description.chars().count() > 2000 {
        return Err(Failure::new(
            StatusCode::UNPROCESSABLE_ENTITY,
            "a description is at most 2000 characters",
        ));
    }
    match state
        .store
        .add_method(name, registration.description.trim())
        .await
    {
        Err(StoreError::Conflict) => Err(Failure::new(
            StatusCode::CONFLICT,
            format!("a method named {name:?} is already registered"),
        )),
        other => Ok(other?),
    }
}

/// Checks a file (off the request threads: a large file takes a while to parse) and
/// stores it as a queued submission of `method_id`.
async fn submit(state: &Shared, method_id: i64, body: Vec<u8>) -> Result<Submission, Failure> {
    let method = state
        .store
        .method(method_id)
        .await?
        .ok_or_else(|| Failure::not_found("method"))?;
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
        let sha256 = sha2::Sha256::digest(text.as_bytes())
            .iter()
            .map(|b| format!("{b:02x}"))
            .collect::<String>();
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
    if let Some(id) = state.store.find_file(method_id, &sha256).await? {
        return Err(duplicate(id));
    }
    let id = match state
        .store
        .add_submission(method_id, &sha256, lines, &text)
        .await
    {
        // Two uploads of one file at once: the second finds the first's row.
        Err(StoreError::Conflict) => {
            let id = state
                .store
                .find_file(method_id, &sha256)
                .await?
                .unwrap_or(0);
            return Err(duplicate(id));
        }
        other => other?,
    };
    let _ = state.queue.send(id);
    state
        .store
        .submission(id)
        .await?
        .ok_or_else(|| Failure::not_found("submission"))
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
/// (the shares a thin link lives on).
async fn leaderboard(state: &Shared) -> Result<Vec<Submission>, Failure> {
    let mut latest: Vec<Submission> = Vec::new();
    for submission in state.store.submissions(None).await? {
        if submission.results.is_some()
            && !latest.iter().any(|s| s.method_id == submission.method_id)
        {
            latest.push(submission);
        }
    }
    let key = |s: &Submission| {
        let results = s.results.as_ref();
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
    Ok(Html(pages::leaderboard(&rows, &state.benchmark)))
}

async fn register_page() -> Html<String> {
    Html(pages::register())
}

async fn register_form(
    State(state): State<AppState>,
    Form(registration): Form<Registration>,
) -> Result<Redirect, Failure> {
    let method = register(&state, &registration)
        .await
        .map_err(Failure::into_html)?;
    Ok(Redirect::to(&format!("/methods/{}", method.id)))
}

async fn upload_page(State(state): State<AppState>) -> Result<Html<String>, Failure> {
    let methods = state
        .store
        .methods()
        .await
        .map_err(|e| Failure::from(e).into_html())?;
    Ok(Html(pages::upload(&methods, &state.settings)))
}

/// The upload form: fields `method` (an id) and `predictions` (the file).
async fn upload_form(
    State(state): State<AppState>,
    mut form: Multipart,
) -> Result<Redirect, Failure> {
    let mut method = None;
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
            Some("predictions") => file = Some(field.bytes().await.map_err(bad)?.to_vec()),
            _ => {}
        }
    }
    let method =
        parse_id(method.as_deref().unwrap_or("").trim(), "method").map_err(Failure::into_html)?;
    let file = file.filter(|f| !f.is_empty()).ok_or_else(|| {
        Failure::new(StatusCode::BAD_REQUEST, "choose a predictions file").into_html()
    })?;
    let submission = submit(&state, method, file)
        .await
        .map_err(Failure::into_html)?;
    Ok(Redirect::to(&format!("/submissions/{}", submission.id)))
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
    let submissions = state
        .store
        .submissions(Some(id))
        .await
        .map_err(|e| Failure::from(e).into_html())?;
    Ok(Html(pages::method(&method, &submissions)))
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
    Ok(Html(pages::submission(&submission)))
}

async fn benchmark_json(State(state): State<AppState>) -> Json<serde_json::Value> {
    let b = &state.benchmark;
    Json(serde_json::json!({
        "sequences": b.sequences.len(),
        "frames_scored": b.scored_frames(),
        "objects": b.objects(),
        "warmup": b.warmup,
        "max_upload_bytes": state.settings.max_upload_bytes,
        "max_rects_per_frame": mroi_tools::predictions::MAX_RECTS_PER_FRAME,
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
) -> Result<(StatusCode, Json<Method>), Failure> {
    let Json(registration) =
        body.map_err(|e| Failure::new(StatusCode::BAD_REQUEST, e.body_text()))?;
    Ok((
        StatusCode::CREATED,
        Json(register(&state, &registration).await?),
    ))
}

/// `POST /api/methods/{id}/submissions`: the body is the file.
async fn upload_json(
    State(state): State<AppState>,
    Path(id): Path<String>,
    body: axum::body::Body,
) -> Result<(StatusCode, Json<Submission>), Failure> {
    let id = parse_id(&id, "method")?;
    let bytes = axum::body::to_bytes(body, state.settings.max_upload_bytes)
        .await
        .map_err(|_| too_large(&state))?;
    Ok((
        StatusCode::ACCEPTED,
        Json(submit(&state, id, bytes.to_vec()).await?),
    ))
}

async fn submission_json(
    State(state): State<AppState>,
    Path(id): Path<String>,
) -> Result<Json<Submission>, Failure> {
    let id = parse_id(&id, "submission")?;
    Ok(Json(
        state
            .store
            .submission(id)
            .await?
            .ok_or_else(|| Failure::not_found("submission"))?,
    ))
}
