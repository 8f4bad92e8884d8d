//! The benchmark server's database over its life: a database made by the server before
//! its schema was versioned (the tables as it created them) is brought up to date at
//! start with every submission kept and scored again per part, on SQLite and (where
//! `MROI_TEST_POSTGRES_URL` is set) PostgreSQL; a backup of the SQLite file taken while
//! the server writes to it opens as a whole database, and restores.

mod common;

use common::Engine;
use maritime_roi::DetectorKind;
use mroi_tools::predictions::Benchmark;
use reqwest::StatusCode;
use serde_json::Value;
use sqlx::Row;

/// The tables as the server created them before migrations were versioned, per engine
/// (its `CREATE TABLE IF NOT EXISTS` statements, verbatim but for the id type).
fn previous_schema(engine: &Engine) -> Vec<String> {
    let id = match engine {
        Engine::Sqlite => "INTEGER PRIMARY KEY AUTOINCREMENT",
        Engine::Postgres(_) => "BIGSERIAL PRIMARY KEY",
    };
    vec![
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
    ]
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_database_of_the_previous_schema_keeps_every_submission() {
    for engine in common::engines() {
        from_previous_schema(&engine).await;
    }
}

async fn from_previous_schema(engine: &Engine) {
    let dir = common::temp_dir(&format!("server-migrate-{}", engine.name()));
    let detectors = [
        DetectorKind::FrameDiff,
        DetectorKind::Gmm,
        DetectorKind::MeanFilter,
    ];
    let (clip, files) = common::benchmark(&dir, &detectors);
    let dataset = mroi_tools::dataset::Dataset::load(&clip).unwrap();
    let reference = Benchmark::new(&[dataset], common::WARMUP).unwrap();

    // The previous server's database: two methods, three submissions (scored, queued,
    // failed), as it stored them.
    let database = engine.new_database(&dir).await;
    sqlx::any::install_default_drivers();
    let connect_url = match engine {
        Engine::Sqlite => format!("{database}?mode=rwc"),
        Engine::Postgres(_) => database.clone(),
    };
    let pool = sqlx::AnyPool::connect(&connect_url).await.unwrap();
    for statement in previous_schema(engine) {
        sqlx::query(&statement).execute(&pool).await.unwrap();
    }
    for (name, created) in [("frame_diff", 1_700_000_000_i64), ("gmm", 1_700_000_100)] {
        sqlx::query("INSERT INTO methods (name, description, created) VALUES ($1, $2, $3)")
            .bind(name)
            .bind("registered before tokens")
            .bind(created)
            .execute(&pool)
            .await
            .unwrap();
    }
    // (method, file, status, results, error)
    type OldSubmission<'a> = (i64, &'a str, &'a str, Option<String>, Option<&'a str>);
    let old: Vec<OldSubmission> = vec![
        (
            1,
            &files[0].1,
            "done",
            Some(
                reference
                    .evaluate(&files[0].1)
                    .unwrap()
                    .1
                    .json()
                    .to_string(),
            ),
            None,
        ),
        (2, &files[1].1, "queued", None, None),
        (
            1,
            &files[2].1,
            "failed",
            None,
            Some("the evaluation failed: test"),
        ),
    ];
    for (k, (method, file, status, results, error)) in old.iter().enumerate() {
        sqlx::query(
            "INSERT INTO submissions (method_id, sha256, lines, predictions, status, results, \
             error, created) VALUES ($1, $2, $3, $4, $5, $6, $7, $8)",
        )
        .bind(*method)
        .bind(format!("{k:064x}"))
        .bind(file.lines().count() as i64)
        .bind(*file)
        .bind(*status)
        .bind(results.clone())
        .bind(*error)
        .bind(1_700_001_000 + k as i64)
        .execute(&pool)
        .await
        .unwrap();
    }
    pool.close().await;

    // The new server brings it up to date.
    let admin = "operator-secret-0123456789";
    let server = common::start_on(&database, &clip, |s| s.admin_token = Some(admin.into())).await;
    assert_eq!(
        server.store.schema_version().await.unwrap(),
        mroi_server::db::SCHEMA_VERSION
    );
    let (url, client) = (server.url.as_str(), reqwest::Client::new());
    assert_eq!(server.store.counts().await.unwrap(), (2, 3));
    for (k, (method, file, status, _, error)) in old.iter().enumerate() {
        let id = k as i64 + 1;
        // The scored and the queued one are scored (again) on the split's parts; the
        // failed one stays as it was.
        let s = common::scored(&client, url, id).await;
        assert_eq!(s["method_id"], *method);
        assert_eq!(s["sha256"], format!("{k:064x}"));
        assert_eq!(s["lines"], file.lines().count());
        assert_eq!(s["created"], 1_700_001_000 + k as i64);
        assert_eq!(
            server.store.predictions(id).await.unwrap().as_deref(),
            Some(*file)
        );
        if *status == "failed" {
            assert_eq!(s["status"], "failed");
            assert_eq!(s["error"].as_str(), *error);
        } else {
            // One block of 50 frames: every scored frame is public, so the scores are the
            // whole benchmark's, as before.
            assert_eq!(s["status"], "done", "{s}");
            let expected: Value =
                serde_json::from_str(&reference.evaluate(file).unwrap().1.json().to_string())
                    .unwrap();
            assert_eq!(s["results"], expected);
        }
    }
    let methods = server.store.methods().await.unwrap();
    assert_eq!(
        methods.iter().map(|m| m.name.as_str()).collect::<Vec<_>>(),
        ["frame_diff", "gmm"]
    );
    // A method from before tokens uploads once the operator has issued it one.
    let variant = files[0].1.replace("\"frame_diff\"", "\"frame_diff_2\"");
    let response = common::upload(&client, url, 1, Some("mroi_guess"), &variant).await;
    assert_eq!(response.status(), StatusCode::FORBIDDEN);
    assert!(response
        .text()
        .await
        .unwrap()
        .contains("registered before tokens"));
    let issued: Value = client
        .post(format!("{url}/api/admin/methods/1/token"))
        .bearer_auth(admin)
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    let token = issued["token"].as_str().unwrap();
    let response = common::upload(&client, url, 1, Some(token), &variant).await;
    assert_eq!(response.status(), StatusCode::ACCEPTED);
    // Opening it again applies nothing twice and keeps what is stored.
    drop(server);
    let again = common::start_on(&database, &clip, |_| {}).await;
    assert_eq!(
        again.store.schema_version().await.unwrap(),
        mroi_server::db::SCHEMA_VERSION
    );
    assert_eq!(again.store.counts().await.unwrap(), (2, 4));
    std::fs::remove_dir_all(&dir).ok();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_backup_taken_while_the_server_writes_opens_whole_and_restores() {
    let dir = common::temp_dir("server-backup");
    let detectors = [DetectorKind::FrameDiff, DetectorKind::Gmm];
    let (clip, files) = common::benchmark(&dir, &detectors);
    let server = common::start(&Engine::Sqlite, &dir, &clip, |s| {
        s.submissions_per_day = 0;
        s.writes_per_minute = 6000.0;
        s.write_burst = 100.0;
    })
    .await;
    let (url, client) = (server.url.clone(), reqwest::Client::new());
    let (method, token) = common::register(&client, &url, "busy").await;
    let first = common::upload(&client, &url, method, Some(&token), &files[0].1).await;
    assert_eq!(first.status(), StatusCode::ACCEPTED);

    // Uploads go on while the backup is taken.
    let writer = {
        let (client, url, token, file) = (
            client.clone(),
            url.clone(),
            token.clone(),
            files[1].1.clone(),
        );
        tokio::spawn(async move {
            for k in 0..20 {
                let file = file.replace("\"gmm\"", &format!("\"gmm_{k}\""));
                let response = common::upload(&client, &url, method, Some(&token), &file).await;
                assert_eq!(response.status(), StatusCode::ACCEPTED);
            }
        })
    };
    let backup = dir.join("backup.sqlite");
    mroi_server::db::backup(&server.database_url, &backup)
        .await
        .unwrap();
    writer.await.unwrap();
    let live = server.store.submissions(None).await.unwrap();
    assert_eq!(live.len(), 21);
    let mut live_files = std::collections::HashMap::new();
    for s in &live {
        live_files.insert(s.id, server.store.predictions(s.id).await.unwrap());
    }
    // A second backup to the same file is refused: a backup never overwrites.
    let again = mroi_server::db::backup(&server.database_url, &backup).await;
    assert!(again.unwrap_err().contains("exists"));

    // The backup opens as a database of its own: the method, and the submissions stored
    // before it was taken, each exactly as the live one.
    let pool = sqlx::AnyPool::connect(&format!("sqlite://{}?mode=ro", backup.display()))
        .await
        .unwrap();
    let check: String = sqlx::query("PRAGMA integrity_check")
        .fetch_one(&pool)
        .await
        .unwrap()
        .get(0);
    assert_eq!(check, "ok");
    pool.close().await;
    let restored_url = format!("sqlite://{}", dir.join("restored.sqlite").display());
    mroi_server::db::restore(&backup, &restored_url)
        .await
        .unwrap();
    // Restoring over an existing database is refused.
    let over = mroi_server::db::restore(&backup, &server.database_url).await;
    assert!(over.unwrap_err().contains("exists"));
    drop(server);
    let restored = common::start_on(&restored_url, &clip, |_| {}).await;
    let kept = restored.store.submissions(None).await.unwrap();
    assert!(
        !kept.is_empty() && kept.len() <= live.len(),
        "{}",
        kept.len()
    );
    for s in &kept {
        let same = live
            .iter()
            .find(|l| l.id == s.id)
            .expect("a submission of the live database");
        assert_eq!(
            (s.method_id, &s.sha256, s.lines, s.created),
            (same.method_id, &same.sha256, same.lines, same.created)
        );
        assert_eq!(
            restored.store.predictions(s.id).await.unwrap(),
            live_files[&s.id]
        );
    }
    assert_eq!(restored.store.methods().await.unwrap().len(), 1);
    // The restored database takes uploads with the method's token.
    let more = files[1].1.replace("\"gmm\"", "\"gmm_after\"");
    let response = common::upload(&client, &restored.url, method, Some(&token), &more).await;
    assert_eq!(response.status(), StatusCode::ACCEPTED);
    std::fs::remove_dir_all(&dir).ok();
}
