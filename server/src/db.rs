//! Storage: methods and submissions, in SQLite (the embedded default) or PostgreSQL,
//! through one code path (sqlx's `Any` driver; the URL picks the database). Only the
//! table definitions differ between the two.

use sqlx::any::{AnyPoolOptions, AnyRow};
use sqlx::AnyPool;
use sqlx::Row;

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
    /// The scores (`mroi_tools::predictions::Scores::json`), once done.
    pub results: Option<serde_json::Value>,
    /// Why scoring failed, if it did.
    pub error: Option<String>,
    /// When it was uploaded, seconds since 1970 (UTC).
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

const SUBMISSION_COLUMNS: &str =
    "s.id, s.method_id, m.name, s.sha256, s.lines, s.status, s.results, s.error, s.created";

fn seconds_now() -> i64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs() as i64)
}

impl Store {
    /// Opens (and for SQLite creates) the database at `url` (`sqlite://FILE` or
    /// `postgres://...`) and creates the tables where missing.
    pub async fn open(url: &str) -> Result<Self, String> {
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
        let id = if sqlite {
            "INTEGER PRIMARY KEY AUTOINCREMENT"
        } else {
            "BIGSERIAL PRIMARY KEY"
        };
        let mut statements = vec![
            format!(
                "CREATE TABLE IF NOT EXISTS methods (id {id}, name TEXT NOT NULL UNIQUE, \
                 description TEXT NOT NULL, created BIGINT NOT NULL)"
            ),
            format!(
                "CREATE TABLE IF NOT EXISTS submissions (id {id}, \
                 method_id BIGINT NOT NULL REFERENCES methods(id), sha256 TEXT NOT NULL, \
                 lines BIGINT NOT NULL, predictions TEXT NOT NULL, status TEXT NOT NULL, \
                 results TEXT, error TEXT, created BIGINT NOT NULL, UNIQUE (method_id, sha256))"
            ),
        ];
        if sqlite {
            // Readers beside the worker's writes; kept in the file once set.
            statements.insert(0, "PRAGMA journal_mode = WAL".into());
        }
        for statement in statements {
            sqlx::query(&statement)
                .execute(&pool)
                .await
                .map_err(|e| format!("cannot create the tables: {e}"))?;
        }
        Ok(Self { pool })
    }

    /// Registers a method; [`StoreError::Conflict`] when the name is taken.
    pub async fn add_method(&self, name: &str, description: &str) -> Result<Method, StoreError> {
        let created = seconds_now();
        let mut tx = self.pool.begin().await?;
        let row = sqlx::query(
            "INSERT INTO methods (name, description, created) VALUES ($1, $2, $3) RETURNING id",
        )
        .bind(name)
        .bind(description)
        .bind(created)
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

    /// The submission of `method_id` with the file hash `sha256`, if there is one.
    pub async fn find_file(&self, method_id: i64, sha256: &str) -> Result<Option<i64>, StoreError> {
        let row = sqlx::query("SELECT id FROM submissions WHERE method_id = $1 AND sha256 = $2")
            .bind(method_id)
            .bind(sha256)
            .fetch_optional(&self.pool)
            .await?;
        Ok(row.map(|r| r.try_get(0)).transpose()?)
    }

    /// Stores a checked file as a queued submission, in one transaction;
    /// [`StoreError::Conflict`] when the method already has this file.
    pub async fn add_submission(
        &self,
        method_id: i64,
        sha256: &str,
        lines: i64,
        predictions: &str,
    ) -> Result<i64, StoreError> {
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
        .bind(seconds_now())
        .fetch_one(&mut *tx)
        .await?;
        tx.commit().await?;
        Ok(row.try_get(0)?)
    }

    fn submission_from(row: &AnyRow) -> Result<Submission, sqlx::Error> {
        let results: Option<String> = row.try_get(6)?;
        let status: String = row.try_get(5)?;
        Ok(Submission {
            id: row.try_get(0)?,
            method_id: row.try_get(1)?,
            method: row.try_get(2)?,
            sha256: row.try_get(3)?,
            lines: row.try_get(4)?,
            status: Status::parse(&status),
            results: results.and_then(|text| serde_json::from_str(&text).ok()),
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

    /// Records the worker's outcome.
    pub async fn finish(
        &self,
        id: i64,
        outcome: Result<serde_json::Value, String>,
    ) -> Result<(), StoreError> {
        let (status, results, error) = match outcome {
            Ok(results) => (Status::Done, Some(results.to_string()), None),
            Err(error) => (Status::Failed, None, Some(error)),
        };
        sqlx::query("UPDATE submissions SET status = $1, results = $2, error = $3 WHERE id = $4")
            .bind(status.as_str())
            .bind(results)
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
