//! Storage: methods and submissions, in SQLite (the embedded default) or PostgreSQL,
//! through one code path (sqlx's `Any` driver; the URL picks the database). The schema
//! is versioned: the migrations in `server/migrations/` (one file for both engines, or
//! one per engine in `sqlite/` and `postgres/` where the text differs: the first step's
//! id columns) are compiled in and applied at start, each once, in order (sqlx's
//! `_sqlx_migrations` table records them).

use sqlx::any::{AnyPoolOptions, AnyRow};
use sqlx::migrate::{Migration, MigrationSource, MigrationType, Migrator};
use sqlx::AnyPool;
use sqlx::Row;
use std::borrow::Cow;

/// The schema's steps, (version, description, SQLite text, PostgreSQL text); a step
/// whose text is the same for both names one file twice.
const MIGRATIONS: &[(i64, &str, &str, &str)] = &[
    (
        1,
        "methods and submissions",
        include_str!("../migrations/sqlite/0001_methods_and_submissions.sql"),
        include_str!("../migrations/postgres/0001_methods_and_submissions.sql"),
    ),
    (
        2,
        "owners and private part",
        include_str!("../migrations/0002_owners_and_private_part.sql"),
        include_str!("../migrations/0002_owners_and_private_part.sql"),
    ),
];

/// The compiled-in migrations of one database engine.
#[derive(Debug)]
struct Embedded {
    sqlite: bool,
}

impl MigrationSource<'static> for Embedded {
    fn resolve(
        self,
    ) -> std::pin::Pin<
        Box<
            dyn std::future::Future<Output = Result<Vec<Migration>, sqlx::error::BoxDynError>>
                + Send,
        >,
    > {
        Box::pin(async move {
            Ok(MIGRATIONS
                .iter()
                .map(|&(version, description, sqlite, postgres)| {
                    Migration::new(
                        version,
                        Cow::Borrowed(description),
                        MigrationType::Simple,
                        Cow::Borrowed(if self.sqlite { sqlite } else { postgres }),
                        false,
                    )
                })
                .collect())
        })
    }
}

/// The newest schema version this build knows.
pub const SCHEMA_VERSION: i64 = MIGRATIONS[MIGRATIONS.len() - 1].0;

/// A registered method.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Method {
    /// Its id.
    pub id: i64,
    /// Its unique name.
    pub name: String,
    /// What it is, as its authors say.
    pub description: String,
    /// When it was registered, seconds since 1970 (UTC).
    pub created: i64,
}

/// A method as the server checks its writes: the method and the SHA-256 (hex) of its
/// upload token (`None` for a method registered before tokens, until the operator
/// issues one).
#[derive(Clone, Debug)]
pub struct Owned {
    /// The method.
    pub method: Method,
    /// Its token's digest.
    pub token_sha256: Option<String>,
}

/// A submission's evaluation state.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Status {
    /// Stored, waiting for the worker.
    Queued,
    /// Scored; `results` holds the scores.
    Done,
    /// The worker could not score it; `error` says why.
    Failed,
}

impl Status {
    fn as_str(self) -> &'static str {
        match self {
            Status::Queued => "queued",
            Status::Done => "done",
            Status::Failed => "failed",
        }
    }

    fn parse(text: &str) -> Status {
        match text {
            "done" => Status::Done,
            "failed" => Status::Failed,
            _ => Status::Queued,
        }
    }
}

/// A stored predictions file and its scores.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Submission {
    /// Its id.
    pub id: i64,
    /// The method it belongs to.
    pub method_id: i64,
    /// That method's name.
    pub method: String,
    /// SHA-256 of the file, hex: a method cannot submit the same file twice.
    pub sha256: String,
    /// Lines (frames) in the file.
    pub lines: i64,
    /// Evaluation state.
    pub status: Status,
    /// The scores on the public part of the frames
    /// (`mroi_tools::predictions::Scores::json`), once done.
    pub results: Option<serde_json::Value>,
    /// The scores on the private part, once done (`None` where the benchmark has no
    /// private part). Stored at once; the server serves them only after the operator
    /// has published them.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub private_results: Option<serde_json::Value>,
    /// Why scoring failed, if it did.
    pub error: Option<String>,
    /// When it was uploaded, seconds since 1970 (UTC).
    pub created: i64,
}

/// A newly stored submission's id and time.
#[derive(Clone, Copy, Debug)]
pub struct Stored {
    /// Its id.
    pub id: i64,
    /// When it was stored, seconds since 1970 (UTC).
    pub created: i64,
}

/// Why a store operation failed.
#[derive(Debug)]
pub enum StoreError {
    /// A unique key is taken (a method's name, a method's file).
    Conflict,
    /// The database failed.
    Database(sqlx::Error),
}

impl From<sqlx::Error> for StoreError {
    fn from(error: sqlx::Error) -> Self {
        match &error {
            sqlx::Error::Database(e) if e.is_unique_violation() => StoreError::Conflict,
            _ => StoreError::Database(error),
        }
    }
}

impl std::fmt::Display for StoreError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            StoreError::Conflict => f.write_str("already stored"),
            StoreError::Database(e) => write!(f, "database error: {e}"),
        }
    }
}

/// The database.
#[derive(Clone, Debug)]
pub struct Store {
    pool: AnyPool,
}

const SUBMISSION_COLUMNS: &str = "s.id, s.method_id, m.name, s.sha256, s.lines, s.status, \
     s.results, s.error, s.created, s.private_results";

/// Seconds since 1970 (UTC), now.
pub fn seconds_now() -> i64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs() as i64)
}

impl Store {
    /// Opens (and for SQLite creates) the database at `url` (`sqlite://FILE` or
    /// `postgres://...`) and brings its schema to [`SCHEMA_VERSION`]: from empty, or
    /// from any earlier version (a database made before versioning counts as version 1).
    pub async fn open(url: &str) -> Result<Self, String> {
        let (pool, sqlite) = connect(url).await?;
        if sqlite {
            // Readers beside the worker's writes; kept in the file once set (outside
            // the migrations: SQLite does not change it inside a transaction).
            sqlx::query("PRAGMA journal_mode = WAL")
                .execute(&pool)
                .await
                .map_err(|e| format!("cannot set the journal mode: {e}"))?;
        }
        let migrator = Migrator::new(Embedded { sqlite })
            .await
            .map_err(|e| format!("cannot read the migrations: {e}"))?;
        migrator
            .run(&pool)
            .await
            .map_err(|e| format!("cannot bring the database's schema up to date: {e}"))?;
        Ok(Self { pool })
    }

    /// The schema version the database is at (the newest migration applied).
    pub async fn schema_version(&self) -> Result<i64, StoreError> {
        let row = sqlx::query("SELECT MAX(version) FROM _sqlx_migrations WHERE success = TRUE")
            .fetch_one(&self.pool)
            .await?;
        Ok(row.try_get::<Option<i64>, _>(0)?.unwrap_or(0))
    }

    /// Registers a method with its token's digest; [`StoreError::Conflict`] when the
    /// name is taken.
    pub async fn add_method(
        &self,
        name: &str,
        description: &str,
        token_sha256: &str,
    ) -> Result<Method, StoreError> {
        let created = seconds_now();
        let mut tx = self.pool.begin().await?;
        let row = sqlx::query(
            "INSERT INTO methods (name, description, created, token_sha256) \
             VALUES ($1, $2, $3, $4) RETURNING id",
        )
        .bind(name)
        .bind(description)
        .bind(created)
        .bind(token_sha256)
        .fetch_one(&mut *tx)
        .await?;
        tx.commit().await?;
        Ok(Method {
            id: row.try_get(0)?,
            name: name.into(),
            description: description.into(),
            created,
        })
    }

    fn method_from(row: &AnyRow) -> Result<Method, sqlx::Error> {
        Ok(Method {
            id: row.try_get(0)?,
            name: row.try_get(1)?,
            description: row.try_get(2)?,
            created: row.try_get(3)?,
        })
    }

    /// Every method, in registration order.
    pub async fn methods(&self) -> Result<Vec<Method>, StoreError> {
        let rows = sqlx::query("SELECT id, name, description, created FROM methods ORDER BY id")
            .fetch_all(&self.pool)
            .await?;
        Ok(rows
            .iter()
            .map(Self::method_from)
            .collect::<Result<_, _>>()?)
    }

    /// One method.
    pub async fn method(&self, id: i64) -> Result<Option<Method>, StoreError> {
        let row = sqlx::query("SELECT id, name, description, created FROM methods WHERE id = $1")
            .bind(id)
            .fetch_optional(&self.pool)
            .await?;
        Ok(row.as_ref().map(Self::method_from).transpose()?)
    }

    /// One method with its token's digest, for checking a write.
    pub async fn owned(&self, id: i64) -> Result<Option<Owned>, StoreError> {
        let row = sqlx::query(
            "SELECT id, name, description, created, token_sha256 FROM methods WHERE id = $1",
        )
        .bind(id)
        .fetch_optional(&self.pool)
        .await?;
        let Some(row) = row else { return Ok(None) };
        Ok(Some(Owned {
            method: Self::method_from(&row)?,
            token_sha256: row.try_get(4)?,
        }))
    }

    /// Replaces a method's token digest (the old token stops working at once).
    pub async fn set_token(&self, id: i64, token_sha256: &str) -> Result<(), StoreError> {
        sqlx::query("UPDATE methods SET token_sha256 = $1 WHERE id = $2")
            .bind(token_sha256)
            .bind(id)
            .execute(&self.pool)
            .await?;
        Ok(())
    }

    /// Replaces a method's description.
    pub async fn set_description(&self, id: i64, description: &str) -> Result<(), StoreError> {
        sqlx::query("UPDATE methods SET description = $1 WHERE id = $2")
            .bind(description)
            .bind(id)
            .execute(&self.pool)
            .await?;
        Ok(())
    }

    /// The creation times of `method_id`'s submissions that count against its quota
    /// (all but those the worker failed to score), oldest first.
    pub async fn counted_submissions(&self, method_id: i64) -> Result<Vec<i64>, StoreError> {
        let rows = sqlx::query(
            "SELECT created FROM submissions WHERE method_id = $1 AND status <> $2 ORDER BY created",
        )
        .bind(method_id)
        .bind(Status::Failed.as_str())
        .fetch_all(&self.pool)
        .await?;
        Ok(rows
            .iter()
            .map(|r| r.try_get(0))
            .collect::<Result<_, _>>()?)
    }

    /// A value of the server's own state (`server_state`), if set.
    pub async fn state(&self, name: &str) -> Result<Option<String>, StoreError> {
        let row = sqlx::query("SELECT value FROM server_state WHERE name = $1")
            .bind(name)
            .fetch_optional(&self.pool)
            .await?;
        Ok(row.map(|r| r.try_get(0)).transpose()?)
    }

    /// Sets a value of the server's own state.
    pub async fn set_state(&self, name: &str, value: &str) -> Result<(), StoreError> {
        sqlx::query(
            "INSERT INTO server_state (name, value) VALUES ($1, $2) \
             ON CONFLICT (name) DO UPDATE SET value = excluded.value",
        )
        .bind(name)
        .bind(value)
        .execute(&self.pool)
        .await?;
        Ok(())
    }

    /// The submission of `method_id` with the file hash `sha256`, if there is one.
    pub async fn find_file(&self, method_id: i64, sha256: &str) -> Result<Option<i64>, StoreError> {
        let row = sqlx::query("SELECT id FROM submissions WHERE method_id = $1 AND sha256 = $2")
            .bind(method_id)
            .bind(sha256)
            .fetch_optional(&self.pool)
            .await?;
        Ok(row.map(|r| r.try_get(0)).transpose()?)
    }

    /// Stores a checked file as a queued submission, in one transaction; returns its id
    /// and time. [`StoreError::Conflict`] when the method already has this file.
    pub async fn add_submission(
        &self,
        method_id: i64,
        sha256: &str,
        lines: i64,
        predictions: &str,
    ) -> Result<Stored, StoreError> {
        let created = seconds_now();
        let mut tx = self.pool.begin().await?;
        let row = sqlx::query(
            "INSERT INTO submissions (method_id, sha256, lines, predictions, status, created) \
             VALUES ($1, $2, $3, $4, $5, $6) RETURNING id",
        )
        .bind(method_id)
        .bind(sha256)
        .bind(lines)
        .bind(predictions)
        .bind(Status::Queued.as_str())
        .bind(created)
        .fetch_one(&mut *tx)
        .await?;
        tx.commit().await?;
        Ok(Stored {
            id: row.try_get(0)?,
            created,
        })
    }

    fn submission_from(row: &AnyRow) -> Result<Submission, sqlx::Error> {
        let results: Option<String> = row.try_get(6)?;
        let private_results: Option<String> = row.try_get(9)?;
        let status: String = row.try_get(5)?;
        Ok(Submission {
            id: row.try_get(0)?,
            method_id: row.try_get(1)?,
            method: row.try_get(2)?,
            sha256: row.try_get(3)?,
            lines: row.try_get(4)?,
            status: Status::parse(&status),
            results: results.and_then(|text| serde_json::from_str(&text).ok()),
            private_results: private_results.and_then(|text| serde_json::from_str(&text).ok()),
            error: row.try_get(7)?,
            created: row.try_get(8)?,
        })
    }

    /// One submission (without its file).
    pub async fn submission(&self, id: i64) -> Result<Option<Submission>, StoreError> {
        let row = sqlx::query(&format!(
            "SELECT {SUBMISSION_COLUMNS} FROM submissions s JOIN methods m ON m.id = s.method_id WHERE s.id = $1"
        ))
        .bind(id)
        .fetch_optional(&self.pool)
        .await?;
        Ok(row.as_ref().map(Self::submission_from).transpose()?)
    }

    /// Submissions, newest first: of one method, or of all.
    pub async fn submissions(&self, method_id: Option<i64>) -> Result<Vec<Submission>, StoreError> {
        let query = format!(
            "SELECT {SUBMISSION_COLUMNS} FROM submissions s JOIN methods m ON m.id = s.method_id \
             WHERE $1 < 0 OR s.method_id = $1 ORDER BY s.id DESC"
        );
        let rows = sqlx::query(&query)
            .bind(method_id.unwrap_or(-1))
            .fetch_all(&self.pool)
            .await?;
        Ok(rows
            .iter()
            .map(Self::submission_from)
            .collect::<Result<_, _>>()?)
    }

    /// The ids of submissions still waiting for the worker (after a restart).
    pub async fn queued(&self) -> Result<Vec<i64>, StoreError> {
        let rows = sqlx::query("SELECT id FROM submissions WHERE status = $1 ORDER BY id")
            .bind(Status::Queued.as_str())
            .fetch_all(&self.pool)
            .await?;
        Ok(rows
            .iter()
            .map(|r| r.try_get(0))
            .collect::<Result<_, _>>()?)
    }

    /// A submission's file.
    pub async fn predictions(&self, id: i64) -> Result<Option<String>, StoreError> {
        let row = sqlx::query("SELECT predictions FROM submissions WHERE id = $1")
            .bind(id)
            .fetch_optional(&self.pool)
            .await?;
        Ok(row.map(|r| r.try_get(0)).transpose()?)
    }

    /// Records the worker's outcome: the public and private part's scores, or why it
    /// could not score.
    pub async fn finish(
        &self,
        id: i64,
        outcome: Result<(serde_json::Value, Option<serde_json::Value>), String>,
    ) -> Result<(), StoreError> {
        let (status, results, private, error) = match outcome {
            Ok((public, private)) => (
                Status::Done,
                Some(public.to_string()),
                private.map(|p| p.to_string()),
                None,
            ),
            Err(error) => (Status::Failed, None, None, Some(error)),
        };
        sqlx::query(
            "UPDATE submissions SET status = $1, results = $2, private_results = $3, error = $4 \
             WHERE id = $5",
        )
        .bind(status.as_str())
        .bind(results)
        .bind(private)
        .bind(error)
        .bind(id)
        .execute(&self.pool)
        .await?;
        Ok(())
    }

    /// Rows in each table: (methods, submissions), for tests that check nothing was
    /// stored.
    pub async fn counts(&self) -> Result<(i64, i64), StoreError> {
        let row = sqlx::query(
            "SELECT (SELECT COUNT(*) FROM methods), (SELECT COUNT(*) FROM submissions)",
        )
        .fetch_one(&self.pool)
        .await?;
        Ok((row.try_get(0)?, row.try_get(1)?))
    }
}

/// Connects to `url`; returns the pool and whether it is SQLite.
async fn connect(url: &str) -> Result<(AnyPool, bool), String> {
    sqlx::any::install_default_drivers();
    let sqlite = url.starts_with("sqlite:");
    let url = if sqlite && !url.contains('?') {
        format!("{url}?mode=rwc")
    } else {
        url.to_string()
    };
    let pool = AnyPoolOptions::new()
        .max_connections(if sqlite { 4 } else { 8 })
        .connect(&url)
        .await
        .map_err(|e| format!("cannot open the database {url}: {e}"))?;
    Ok((pool, sqlite))
}

/// The SQLite file of a `sqlite://FILE[?...]` URL.
fn sqlite_file(url: &str) -> Result<&str, String> {
    let rest = url
        .strip_prefix("sqlite://")
        .or_else(|| url.strip_prefix("sqlite:"))
        .ok_or_else(|| format!("{url:?} is not a sqlite://FILE database"))?;
    Ok(rest.split('?').next().unwrap_or(rest))
}

/// Copies the SQLite database at `url` into a new file `to`, consistent as of one
/// moment, while a server goes on reading and writing it (`VACUUM INTO`: one read
/// transaction, which in WAL mode blocks no writer; the copy is compacted and holds no
/// write-ahead log of its own). Refuses when `to` exists.
pub async fn backup(url: &str, to: &std::path::Path) -> Result<(), String> {
    let file = sqlite_file(url)?;
    if !std::path::Path::new(file).exists() {
        return Err(format!("no database file {file}"));
    }
    if to.exists() {
        return Err(format!(
            "{} exists: a backup goes to a new file",
            to.display()
        ));
    }
    let to_text = to
        .to_str()
        .ok_or_else(|| format!("{} is not UTF-8", to.display()))?;
    let (pool, _) = connect(&format!("sqlite://{file}?mode=ro")).await?;
    sqlx::query("VACUUM INTO $1")
        .bind(to_text)
        .execute(&pool)
        .await
        .map_err(|e| format!("the backup into {} failed: {e}", to.display()))?;
    pool.close().await;
    Ok(())
}

/// Restores a backup made by [`backup`] as the database at `url` (which must not exist
/// yet: move the damaged file away first, with the server stopped). The backup is
/// checked (`PRAGMA integrity_check`, a schema this build knows) before anything is
/// written.
pub async fn restore(from: &std::path::Path, url: &str) -> Result<(), String> {
    let file = sqlite_file(url)?;
    if std::path::Path::new(file).exists() {
        return Err(format!(
            "{file} exists: stop the server and move it away before restoring over it"
        ));
    }
    let from_text = from
        .to_str()
        .ok_or_else(|| format!("{} is not UTF-8", from.display()))?;
    if !from.is_file() {
        return Err(format!("no backup file {from_text}"));
    }
    let (pool, _) = connect(&format!("sqlite://{from_text}?mode=ro")).await?;
    let check: String = sqlx::query("PRAGMA integrity_check")
        .fetch_one(&pool)
        .await
        .and_then(|r| r.try_get(0))
        .map_err(|e| format!("{from_text} is not a readable SQLite database: {e}"))?;
    if check != "ok" {
        return Err(format!(
            "{from_text} fails SQLite's integrity check: {check}"
        ));
    }
    let version: Option<i64> =
        sqlx::query("SELECT MAX(version) FROM _sqlx_migrations WHERE success = TRUE")
            .fetch_one(&pool)
            .await
            .and_then(|r| r.try_get(0))
            .map_err(|e| format!("{from_text} is not a benchmark database: {e}"))?;
    match version {
        Some(v) if (1..=SCHEMA_VERSION).contains(&v) => {}
        other => {
            return Err(format!(
                "{from_text} has schema version {other:?}; this server knows 1 to {SCHEMA_VERSION}"
            ))
        }
    }
    sqlx::query("VACUUM INTO $1")
        .bind(file)
        .execute(&pool)
        .await
        .map_err(|e| format!("cannot write {file}: {e}"))?;
    pool.close().await;
    Ok(())
}
