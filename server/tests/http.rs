//! The benchmark server over HTTP on a loopback port, against SQLite and (where
//! `MROI_TEST_POSTGRES_URL` is set, as scripts/test.sh sets it) PostgreSQL: uploads are
//! scored exactly as `mroi eval --predictions` scores them; every kind of bad upload
//! gets a 4xx that says what is wrong (and on which line) while the database stays as it
//! was; a method's writes need its token; the submission policy holds; the private
//! part's scores stay out of every response until published; every write is logged.

mod common;

use maritime_roi::DetectorKind;
use mroi_tools::predictions::Benchmark;
use reqwest::StatusCode;
use serde_json::{json, Value};

use common::{register, scored, Engine};

async fn upload(
    client: &reqwest::Client,
    url: &str,
    method: (i64, &str),
    file: &str,
) -> reqwest::Response {
    common::upload(client, url, method.0, Some(method.1), file).await
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn uploads_are_scored_as_mroi_eval_scores_them_and_bad_ones_change_nothing() {
    for engine in common::engines() {
        scored_as_mroi_eval_and_bad_uploads_change_nothing(&engine).await;
    }
}

async fn scored_as_mroi_eval_and_bad_uploads_change_nothing(engine: &Engine) {
    let dir = common::temp_dir(&format!("server-http-{}", engine.name()));
    let detectors = [DetectorKind::FrameDiff, DetectorKind::Gmm];
    let (clip, files) = common::benchmark(&dir, &detectors);
    let server = common::start(engine, &dir, &clip, |_| {}).await;
    assert_eq!(
        server.store.schema_version().await.unwrap(),
        mroi_server::db::SCHEMA_VERSION,
        "a new database gets every migration"
    );
    let (url, client) = (server.url.as_str(), reqwest::Client::new());

    // What `mroi eval --predictions FILE --warmup 4` computes (the same function).
    let dataset = mroi_tools::dataset::Dataset::load(&clip).unwrap();
    let reference = Benchmark::new(&[dataset], common::WARMUP).unwrap();

    let mut ids = Vec::new();
    for (name, file) in &files {
        let (method, token) = register(&client, url, name).await;
        let response = upload(&client, url, (method, &token), file).await;
        assert_eq!(response.status(), StatusCode::ACCEPTED);
        let id = response.json::<Value>().await.unwrap()["id"]
            .as_i64()
            .unwrap();
        let submission = scored(&client, url, id).await;
        assert_eq!(submission["status"], "done", "{submission}");
        let (_, expected) = reference.evaluate(file).unwrap();
        // Compared through the same JSON text the server stores, so any difference is
        // one of the scores, not of number formatting.
        let expected: Value = serde_json::from_str(&expected.json().to_string()).unwrap();
        assert_eq!(submission["results"], expected, "{name}");
        assert!(
            expected["R@5"].as_f64().unwrap() > 0.3,
            "{name}: {expected}"
        );
        ids.push((name.clone(), method, id, token));
    }

    // The leaderboard shows both, in the JSON and on the page; the pages name them.
    let board: Value = common::get_json(&client, &format!("{url}/api/leaderboard")).await;
    assert_eq!(board.as_array().unwrap().len(), 2, "{board}");
    let page = common::get_text(&client, &format!("{url}/")).await;
    for (name, method, id, _) in &ids {
        assert!(
            page.contains(&format!("<a href=\"/methods/{method}\">{name}</a>")),
            "{page}"
        );
        let result = common::get_text(&client, &format!("{url}/submissions/{id}")).await;
        assert!(
            result.contains("<svg") && result.contains("R@95"),
            "{result}"
        );
    }
    // The annotations are not served.
    for path in ["/clip/truth.jsonl", "/truth.jsonl", "/api/annotations"] {
        let status = client
            .get(format!("{url}{path}"))
            .send()
            .await
            .unwrap()
            .status();
        assert_eq!(status, StatusCode::NOT_FOUND, "{path}");
    }

    // Bad uploads: the status, a message naming the fault, and nothing stored.
    let (_, method, _, token) = ids[0].clone();
    let method = (method, token.as_str());
    let good = &files[0].1;
    let lines: Vec<&str> = good.lines().collect();
    let with_line = |index: usize, replacement: &str| {
        let mut copy: Vec<String> = lines.iter().map(|l| l.to_string()).collect();
        copy[index] = replacement.to_string();
        copy.join("\n") + "\n"
    };
    let first_id: u64 = serde_json::from_str::<Value>(lines[0]).unwrap()["image_id"]
        .as_u64()
        .unwrap();
    let rect_line = |roi: &str| format!("{{\"image_id\":{},\"rois\":[{roi}]}}", first_id + 1);
    let cases: Vec<(&str, String, StatusCode, &str, Option<u64>)> = vec![
        (
            "malformed JSON",
            with_line(2, "{\"image_id\": 7, \"rois\": [[1,2"),
            StatusCode::UNPROCESSABLE_ENTITY,
            "not valid JSON",
            Some(3),
        ),
        (
            "unknown image",
            with_line(1, "{\"image_id\":999999,\"rois\":[]}"),
            StatusCode::UNPROCESSABLE_ENTITY,
            "image 999999 is not in the benchmark",
            Some(2),
        ),
        (
            "missing frames",
            lines[..lines.len() - 2].join("\n"),
            StatusCode::UNPROCESSABLE_ENTITY,
            "scored frames have no line",
            None,
        ),
        (
            "NaN",
            with_line(1, &rect_line("[1,2,3,NaN,0.5]")),
            StatusCode::UNPROCESSABLE_ENTITY,
            "not valid JSON",
            Some(2),
        ),
        (
            "NaN as a string",
            with_line(1, &rect_line("[1,2,3,\"NaN\",0.5]")),
            StatusCode::UNPROCESSABLE_ENTITY,
            "h is not a finite number",
            Some(2),
        ),
        (
            "negative width",
            with_line(1, &rect_line("[10,20,-4,4,0.5]")),
            StatusCode::UNPROCESSABLE_ENTITY,
            "width and height must be positive",
            Some(2),
        ),
        (
            "negative position",
            with_line(1, &rect_line("[-10,20,4,4,0.5]")),
            StatusCode::UNPROCESSABLE_ENTITY,
            "negative position",
            Some(2),
        ),
        (
            "outside the frame",
            with_line(1, &rect_line("[470,20,40,4,0.5]")),
            StatusCode::UNPROCESSABLE_ENTITY,
            "reaches past the 480x270 frame",
            Some(2),
        ),
        (
            "an image twice",
            with_line(1, lines[0]),
            StatusCode::UNPROCESSABLE_ENTITY,
            "was already given on line 1",
            Some(2),
        ),
        (
            "empty",
            String::new(),
            StatusCode::UNPROCESSABLE_ENTITY,
            "holds no predictions",
            None,
        ),
        (
            "not text",
            "\u{0}\u{ff}".into(),
            StatusCode::UNPROCESSABLE_ENTITY,
            "not valid JSON",
            Some(1),
        ),
        (
            "duplicate submission",
            good.clone(),
            StatusCode::CONFLICT,
            "already submitted",
            None,
        ),
    ];
    let before = server.store.counts().await.unwrap();
    for (what, file, status, message, line) in cases {
        let response = upload(&client, url, method, &file).await;
        assert_eq!(response.status(), status, "{what}");
        let body: Value = response.json().await.unwrap();
        let error = body["error"].as_str().unwrap_or_default();
        assert!(error.contains(message), "{what}: {body}");
        assert_eq!(body["line"].as_u64(), line, "{what}: {body}");
        if let Some(line) = line {
            assert!(
                error.starts_with(&format!("line {line}: ")),
                "{what}: {error}"
            );
        }
        assert_eq!(
            server.store.counts().await.unwrap(),
            before,
            "{what} stored something"
        );
    }
    // Not UTF-8 at all.
    let response = client
        .post(format!("{url}/api/methods/{}/submissions", method.0))
        .bearer_auth(method.1)
        .body(vec![0xffu8, 0xfe, 0x00])
        .send()
        .await
        .unwrap();
    assert_eq!(response.status(), StatusCode::UNPROCESSABLE_ENTITY);
    assert!(response.text().await.unwrap().contains("not UTF-8"));
    // No such method; a taken name; a bad registration.
    let response = upload(&client, url, (12345, method.1), good).await;
    assert_eq!(response.status(), StatusCode::NOT_FOUND);
    let response = client
        .post(format!("{url}/api/methods"))
        .json(&json!({"name": ids[0].0}))
        .send()
        .await
        .unwrap();
    assert_eq!(response.status(), StatusCode::CONFLICT);
    assert!(response
        .text()
        .await
        .unwrap()
        .contains("already registered"));
    let response = client
        .post(format!("{url}/api/methods"))
        .header("content-type", "application/json")
        .body("{\"name\": ")
        .send()
        .await
        .unwrap();
    assert_eq!(response.status(), StatusCode::BAD_REQUEST);
    assert_eq!(server.store.counts().await.unwrap(), before);
    std::fs::remove_dir_all(&dir).ok();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn large_uploads_and_fast_clients_are_refused_with_a_message() {
    for engine in common::engines() {
        large_uploads_and_fast_clients(&engine).await;
    }
}

async fn large_uploads_and_fast_clients(engine: &Engine) {
    let dir = common::temp_dir(&format!("server-limits-{}", engine.name()));
    let (clip, files) = common::benchmark(&dir, &[DetectorKind::FrameDiff]);
    let file = &files[0].1;
    let server = common::start(engine, &dir, &clip, |s| {
        s.max_upload_bytes = file.len() - 1;
        s.writes_per_minute = 1.0;
        s.write_burst = 3.0;
    })
    .await;
    let (url, client) = (server.url.as_str(), reqwest::Client::new());
    let (method, token) = register(&client, url, "frame_diff").await;
    let before = server.store.counts().await.unwrap();

    // One byte over the limit: 413, through the API and through the form.
    let response = upload(&client, url, (method, &token), file).await;
    assert_eq!(response.status(), StatusCode::PAYLOAD_TOO_LARGE);
    assert!(response
        .text()
        .await
        .unwrap()
        .contains("larger than this server accepts"));
    let form = reqwest::multipart::Form::new()
        .text("method", method.to_string())
        .text("token", token.clone())
        .part(
            "predictions",
            reqwest::multipart::Part::bytes(file.as_bytes().to_vec()).file_name("rois.jsonl"),
        );
    let response = client
        .post(format!("{url}/upload"))
        .multipart(form)
        .send()
        .await
        .unwrap();
    assert_eq!(response.status(), StatusCode::PAYLOAD_TOO_LARGE);
    assert!(response
        .text()
        .await
        .unwrap()
        .contains("larger than this server accepts"));
    assert_eq!(server.store.counts().await.unwrap(), before);

    // Three writes at once were allowed (a registration and the two uploads); the
    // fourth is refused with the time to wait, and reading is not limited.
    let response = upload(&client, url, (method, &token), file).await;
    assert_eq!(response.status(), StatusCode::TOO_MANY_REQUESTS);
    assert!(response.headers().get("retry-after").is_some());
    assert!(response
        .text()
        .await
        .unwrap()
        .contains("at most 1 a minute"));
    for _ in 0..20 {
        let status = client.get(format!("{url}/")).send().await.unwrap().status();
        assert_eq!(status, StatusCode::OK);
    }
    assert_eq!(server.store.counts().await.unwrap(), before);
    std::fs::remove_dir_all(&dir).ok();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_upload_form_stores_and_scores_a_file_with_the_token_registration_showed() {
    for engine in common::engines() {
        upload_form(&engine).await;
    }
}

async fn upload_form(engine: &Engine) {
    let dir = common::temp_dir(&format!("server-form-{}", engine.name()));
    let (clip, files) = common::benchmark(&dir, &[DetectorKind::MeanFilter]);
    let server = common::start(engine, &dir, &clip, |_| {}).await;
    let (url, client) = (server.url.as_str(), reqwest::Client::new());
    let response = client
        .post(format!("{url}/register"))
        .form(&[("name", "mean <filter>"), ("description", "3x3 & more")])
        .send()
        .await
        .unwrap();
    assert_eq!(response.status(), StatusCode::OK);
    let page = response.text().await.unwrap();
    assert!(
        page.contains("mean &lt;filter&gt;") && page.contains("3x3 &amp; more"),
        "{page}"
    );
    // The page shows the token once; the upload form needs it.
    let token = page
        .split("<code id=\"token\">")
        .nth(1)
        .and_then(|rest| rest.split("</code>").next())
        .expect("the registration page shows the token")
        .to_string();
    assert!(token.starts_with(mroi_server::token::PREFIX), "{token}");
    let method = server.store.methods().await.unwrap()[0].id;
    let form = |token: &str| {
        reqwest::multipart::Form::new()
            .text("method", method.to_string())
            .text("token", token.to_string())
            .part(
                "predictions",
                reqwest::multipart::Part::bytes(files[0].1.as_bytes().to_vec())
                    .file_name("rois.jsonl"),
            )
    };
    for (token, status, message) in [
        ("", StatusCode::UNAUTHORIZED, "needs its token"),
        ("mroi_0123", StatusCode::FORBIDDEN, "is not the token of"),
    ] {
        let response = client
            .post(format!("{url}/upload"))
            .multipart(form(token))
            .send()
            .await
            .unwrap();
        assert_eq!(response.status(), status);
        let page = response.text().await.unwrap();
        assert!(page.contains(message), "{page}");
        assert_eq!(server.store.counts().await.unwrap(), (1, 0));
    }
    let response = client
        .post(format!("{url}/upload"))
        .multipart(form(&token))
        .send()
        .await
        .unwrap();
    assert_eq!(response.status(), StatusCode::OK);
    assert!(
        response.url().path().starts_with("/submissions/"),
        "{}",
        response.url()
    );
    let id: i64 = response.url().path()["/submissions/".len()..]
        .parse()
        .unwrap();
    let submission = scored(&client, url, id).await;
    assert_eq!(submission["status"], "done");
    // The submission page shows the scores the API gives.
    let page = common::get_text(&client, &format!("{url}/submissions/{id}")).await;
    let r5 = format!(
        "<td>{:.1}</td>",
        100.0 * submission["results"]["R@5"].as_f64().unwrap()
    );
    assert!(page.contains(&r5), "{r5} in {page}");
    // A form error is a page with the message.
    let response = client
        .post(format!("{url}/upload"))
        .multipart(
            reqwest::multipart::Form::new()
                .text("method", method.to_string())
                .text("token", token.clone()),
        )
        .send()
        .await
        .unwrap();
    assert_eq!(response.status(), StatusCode::BAD_REQUEST);
    assert!(response
        .text()
        .await
        .unwrap()
        .contains("choose a predictions file"));
    std::fs::remove_dir_all(&dir).ok();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_method_s_writes_need_its_own_token_and_every_write_is_logged() {
    for engine in common::engines() {
        writes_need_the_token(&engine).await;
    }
}

async fn writes_need_the_token(engine: &Engine) {
    let dir = common::temp_dir(&format!("server-tokens-{}", engine.name()));
    let (clip, files) = common::benchmark(&dir, &[DetectorKind::FrameDiff]);
    let file = &files[0].1;
    let admin = "operator-secret-0123456789";
    let server = common::start(engine, &dir, &clip, |s| s.admin_token = Some(admin.into())).await;
    let (url, client) = (server.url.as_str(), reqwest::Client::new());
    let (mine, my_token) = register(&client, url, "mine").await;
    let (theirs, their_token) = register(&client, url, "theirs").await;
    assert_ne!(my_token, their_token);
    // The token is in the registration's answer only: not in the method list, nor
    // stored as itself.
    let methods = common::get_text(&client, &format!("{url}/api/methods")).await;
    assert!(
        !methods.contains(&my_token) && !methods.contains("token"),
        "{methods}"
    );

    let before = server.store.counts().await.unwrap();
    let refusals: Vec<(&str, Option<String>, StatusCode, &str)> = vec![
        (
            "no token",
            None,
            StatusCode::UNAUTHORIZED,
            "needs its token",
        ),
        (
            "another method's token",
            Some(format!("Bearer {their_token}")),
            StatusCode::FORBIDDEN,
            "is not the token of \"mine\"",
        ),
        (
            "a made-up token",
            Some(format!("Bearer {}x", &my_token[..my_token.len() - 1])),
            StatusCode::FORBIDDEN,
            "is not the token",
        ),
        (
            "not a bearer token",
            Some(format!("Basic {my_token}")),
            StatusCode::UNAUTHORIZED,
            "needs its token",
        ),
        (
            "an empty one",
            Some("Bearer ".into()),
            StatusCode::UNAUTHORIZED,
            "needs its token",
        ),
        (
            "the admin's token",
            Some(format!("Bearer {admin}")),
            StatusCode::FORBIDDEN,
            "is not the token",
        ),
    ];
    for (what, authorization, status, message) in &refusals {
        for request in [
            client
                .post(format!("{url}/api/methods/{mine}/submissions"))
                .body(file.clone()),
            client
                .patch(format!("{url}/api/methods/{mine}"))
                .json(&json!({"description": "changed"})),
            client.post(format!("{url}/api/methods/{mine}/token")),
        ] {
            let request = match authorization {
                Some(value) => request.header("authorization", value),
                None => request,
            };
            let response = request.send().await.unwrap();
            assert_eq!(response.status(), *status, "{what}");
            if *status == StatusCode::UNAUTHORIZED {
                assert!(
                    response.headers()["www-authenticate"]
                        .to_str()
                        .unwrap()
                        .starts_with("Bearer"),
                    "{what}"
                );
            }
            let body: Value = response.json().await.unwrap();
            assert!(
                body["error"].as_str().unwrap().contains(message),
                "{what}: {body}"
            );
            assert_eq!(server.store.counts().await.unwrap(), before, "{what}");
        }
    }
    let stored = server.store.method(mine).await.unwrap().unwrap();
    assert_eq!(stored.description, "the library's detector");

    // With its own token: accepted.
    let response = upload(&client, url, (mine, &my_token), file).await;
    assert_eq!(response.status(), StatusCode::ACCEPTED);
    let submission = response.json::<Value>().await.unwrap()["id"]
        .as_i64()
        .unwrap();
    assert_eq!(server.store.counts().await.unwrap(), (2, 1));
    let response = client
        .patch(format!("{url}/api/methods/{mine}"))
        .bearer_auth(&my_token)
        .json(&json!({"description": "frame differencing, 3 frames"}))
        .send()
        .await
        .unwrap();
    assert_eq!(response.status(), StatusCode::OK);
    assert_eq!(
        server
            .store
            .method(mine)
            .await
            .unwrap()
            .unwrap()
            .description,
        "frame differencing, 3 frames"
    );

    // Rotation: the new token works, the old one no longer does.
    let response = client
        .post(format!("{url}/api/methods/{mine}/token"))
        .bearer_auth(&my_token)
        .send()
        .await
        .unwrap();
    assert_eq!(response.status(), StatusCode::OK);
    let rotated = response.json::<Value>().await.unwrap()["token"]
        .as_str()
        .unwrap()
        .to_string();
    assert_ne!(rotated, my_token);
    let other_file = file.replace("\"frame_diff\"", "\"frame_diff_2\"");
    let response = upload(&client, url, (mine, &my_token), &other_file).await;
    assert_eq!(response.status(), StatusCode::FORBIDDEN);
    let response = upload(&client, url, (mine, &rotated), &other_file).await;
    assert_eq!(response.status(), StatusCode::ACCEPTED);
    // The other method's token still works for its own method only.
    let response = upload(&client, url, (theirs, &their_token), file).await;
    assert_eq!(response.status(), StatusCode::ACCEPTED);

    // The operator issues a token with the admin token, and only with it.
    for (authorization, status) in [
        (None, StatusCode::UNAUTHORIZED),
        (Some(their_token.as_str()), StatusCode::FORBIDDEN),
        (Some(admin), StatusCode::OK),
    ] {
        let mut request = client.post(format!("{url}/api/admin/methods/{theirs}/token"));
        if let Some(token) = authorization {
            request = request.bearer_auth(token);
        }
        assert_eq!(request.send().await.unwrap().status(), status);
    }
    let response = upload(&client, url, (theirs, &their_token), &other_file).await;
    assert_eq!(
        response.status(),
        StatusCode::FORBIDDEN,
        "the old token after issue"
    );

    // The log: one line per write, with its route, status and method.
    let writes: Vec<Value> = server
        .log
        .lines()
        .into_iter()
        .filter(|l| l["event"] == "write")
        .collect();
    let expected_writes = 2 + refusals.len() * 3 + 1 + 1 + 1 + 2 + 1 + 3 + 1;
    assert_eq!(writes.len(), expected_writes, "{writes:#?}");
    for line in &writes {
        assert!(line["time"].as_str().unwrap().ends_with('Z'), "{line}");
        assert_eq!(line["client"], "127.0.0.1");
        assert!(line["status"].as_u64().is_some() && line["ms"].as_f64().is_some());
        assert!(line["request"].as_str().unwrap().starts_with("P"), "{line}");
    }
    let accepted = writes
        .iter()
        .find(|l| l["status"] == 202)
        .expect("the accepted upload");
    assert_eq!(
        accepted["request"],
        format!("POST /api/methods/{mine}/submissions")
    );
    assert_eq!(accepted["method"], mine);
    assert_eq!(accepted["submission"], submission);
    let refused = writes.iter().find(|l| l["status"] == 403).unwrap();
    assert_eq!(refused["method"], mine);
    assert!(refused["error"]
        .as_str()
        .unwrap()
        .contains("is not the token"));
    // The worker's scores are logged too.
    common::scored(&client, url, submission).await;
    let log = server.log.lines();
    assert!(
        log.iter().any(|l| l["event"] == "scored"
            && l["submission"] == submission
            && l["status"] == "done"),
        "{log:#?}"
    );
    std::fs::remove_dir_all(&dir).ok();
}

/// `file` for another method name: the same rectangles, another file (another hash).
fn variant(file: &str, k: usize) -> String {
    file.replace("\"frame_diff\"", &format!("\"frame_diff_{k}\""))
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_submission_policy_refuses_the_upload_after_the_quota_and_says_when() {
    for engine in common::engines() {
        submission_policy(&engine).await;
    }
}

async fn submission_policy(engine: &Engine) {
    let dir = common::temp_dir(&format!("server-quota-{}", engine.name()));
    let (clip, files) = common::benchmark(&dir, &[DetectorKind::FrameDiff]);
    let file = &files[0].1;
    let server = common::start(engine, &dir, &clip, |s| s.submissions_per_day = 2).await;
    let (url, client) = (server.url.as_str(), reqwest::Client::new());
    let (method, token) = register(&client, url, "quota").await;
    for k in 0..2 {
        let response = upload(&client, url, (method, &token), &variant(file, k)).await;
        assert_eq!(response.status(), StatusCode::ACCEPTED);
    }
    let before = server.store.counts().await.unwrap();
    let response = upload(&client, url, (method, &token), &variant(file, 2)).await;
    assert_eq!(response.status(), StatusCode::TOO_MANY_REQUESTS);
    let wait: u64 = response.headers()["retry-after"]
        .to_str()
        .unwrap()
        .parse()
        .unwrap();
    assert!((86_000..=86_400).contains(&wait), "{wait}");
    let message = response.json::<Value>().await.unwrap()["error"]
        .as_str()
        .unwrap()
        .to_string();
    assert!(
        message.contains("2 scored submissions in the last 24 hours")
            && message.contains("the next is possible at ")
            && message.contains(" UTC (in "),
        "{message}"
    );
    assert_eq!(server.store.counts().await.unwrap(), before);
    // Another method has its own quota.
    let (other, other_token) = register(&client, url, "another").await;
    let response = upload(&client, url, (other, &other_token), file).await;
    assert_eq!(response.status(), StatusCode::ACCEPTED);
    drop(server);

    // Uploads at the same moment cannot both take the last place.
    let server = common::start(engine, &dir, &clip, |s| s.submissions_per_day = 2).await;
    let url = server.url.clone();
    let (method, token) = register(&client, &url, "at once").await;
    let uploads: Vec<_> = (0..4)
        .map(|k| {
            let (client, url, token, file) =
                (client.clone(), url.clone(), token.clone(), variant(file, k));
            tokio::spawn(async move {
                upload(&client, &url, (method, &token), &file)
                    .await
                    .status()
            })
        })
        .collect();
    let mut statuses = Vec::new();
    for upload in uploads {
        statuses.push(upload.await.unwrap());
    }
    statuses.sort();
    assert_eq!(
        statuses,
        [
            StatusCode::ACCEPTED,
            StatusCode::ACCEPTED,
            StatusCode::TOO_MANY_REQUESTS,
            StatusCode::TOO_MANY_REQUESTS
        ]
    );
    assert_eq!(server.store.counts().await.unwrap(), (1, 2));
    drop(server);

    // The limit in all.
    let server = common::start(engine, &dir, &clip, |s| {
        s.submissions_per_day = 0;
        s.submissions_total = 3;
    })
    .await;
    let url = server.url.as_str();
    let (method, token) = register(&client, url, "in all").await;
    for k in 0..3 {
        let response = upload(&client, url, (method, &token), &variant(file, k)).await;
        assert_eq!(response.status(), StatusCode::ACCEPTED);
    }
    let response = upload(&client, url, (method, &token), &variant(file, 3)).await;
    assert_eq!(response.status(), StatusCode::FORBIDDEN);
    assert!(response
        .text()
        .await
        .unwrap()
        .contains("the most this server takes from one method"));
    assert_eq!(server.store.counts().await.unwrap(), (1, 3));
    std::fs::remove_dir_all(&dir).ok();
}

/// Every key of a JSON value, at every depth.
fn keys(value: &Value, out: &mut Vec<String>) {
    match value {
        Value::Object(map) => {
            for (k, v) in map {
                out.push(k.clone());
                keys(v, out);
            }
        }
        Value::Array(items) => items.iter().for_each(|v| keys(v, out)),
        _ => {}
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn private_scores_are_in_no_response_until_published_then_in_them() {
    for engine in common::engines() {
        private_part(&engine).await;
    }
}

async fn private_part(engine: &Engine) {
    let dir = common::temp_dir(&format!("server-private-{}", engine.name()));
    let (clip, _) = common::benchmark(&dir, &[DetectorKind::FrameDiff]);
    let admin = "operator-secret-0123456789";
    let settings = |s: &mut mroi_server::Settings| {
        s.split_block_frames = 2;
        s.split_seed = 7;
        s.admin_token = Some(admin.into());
    };
    let server = common::start(engine, &dir, &clip, settings).await;
    let (url, client) = (server.url.as_str(), reqwest::Client::new());

    // The split, as the server makes it; a file that finds every object of the private
    // frames (their boxes as rectangles) and proposes nothing in the public ones.
    let dataset = mroi_tools::dataset::Dataset::load(&clip).unwrap();
    let reference = Benchmark::new(std::slice::from_ref(&dataset), common::WARMUP).unwrap();
    let split = mroi_server::split::Split::new(&reference, 7, 2, 0.5);
    assert_eq!((split.public_frames, split.private_frames), (6, 4));
    let mut file = String::new();
    let mut private_lines = String::new();
    for sample in dataset.sequences.iter().flat_map(|s| &s.samples) {
        let rois: Vec<String> = if split.is_private(sample.id) {
            sample
                .boxes
                .iter()
                .map(|b| format!("[{},{},{},{},0.9]", b.x, b.y, b.w, b.h))
                .collect()
        } else {
            Vec::new()
        };
        let line = format!(
            "{{\"image_id\":{},\"method\":\"oracle\",\"rois\":[{}]}}\n",
            sample.id,
            rois.join(",")
        );
        if split.is_private(sample.id) {
            private_lines += &line;
        }
        file += &line;
    }
    // What the private part's scores must be: the metric on those frames alone.
    let expected_private =
        reference.score(&mroi_tools::predictions::parse(&private_lines).unwrap());
    assert_eq!(expected_private.recall(2), 1.0);
    let expected_private: Value =
        serde_json::from_str(&expected_private.json().to_string()).unwrap();

    let (method, token) = register(&client, url, "oracle").await;
    let response = upload(&client, url, (method, &token), &file).await;
    assert_eq!(response.status(), StatusCode::ACCEPTED);
    let upload_answer = response.text().await.unwrap();
    let id = serde_json::from_str::<Value>(&upload_answer).unwrap()["id"]
        .as_i64()
        .unwrap();
    let submission = scored(&client, url, id).await;
    assert_eq!(submission["results"]["R@5"], 0.0, "{submission}");
    assert_eq!(submission["results"]["frames_evaluated"], 6);

    let json_routes = [
        "/api/benchmark".to_string(),
        "/api/leaderboard".into(),
        "/api/methods".into(),
        format!("/api/submissions/{id}"),
    ];
    let page_routes = [
        "/".to_string(),
        "/register".into(),
        "/upload".into(),
        format!("/methods/{method}"),
        format!("/submissions/{id}"),
    ];
    // Before: no response holds the private part's scores (a 100.0 anywhere would
    // be them: the public part's recall is 0).
    let mut answers = vec![upload_answer];
    for route in &json_routes {
        let text = common::get_text(&client, &format!("{url}{route}")).await;
        let mut found = Vec::new();
        keys(&serde_json::from_str(&text).unwrap(), &mut found);
        assert!(
            !found.iter().any(|k| k == "private_results"),
            "{route}: {text}"
        );
        answers.push(text);
    }
    for route in &page_routes {
        let text = common::get_text(&client, &format!("{url}{route}")).await;
        assert!(
            !text.contains("Private part") && !text.contains("private R@"),
            "{route}"
        );
        answers.push(text);
    }
    for answer in &answers {
        assert!(
            !answer.contains("100.0") && !answer.contains("\"R@5\":1.0"),
            "{answer}"
        );
    }
    let benchmark = common::get_json(&client, &format!("{url}/api/benchmark")).await;
    assert_eq!(benchmark["ranked_by"], "public");
    assert_eq!(benchmark["private"]["frames"], 4);

    // Publishing needs the admin token.
    for (token, status) in [
        (None, StatusCode::UNAUTHORIZED),
        (Some(token.as_str()), StatusCode::FORBIDDEN),
    ] {
        let mut request = client.post(format!("{url}/api/admin/publish"));
        if let Some(token) = token {
            request = request.bearer_auth(token);
        }
        assert_eq!(request.send().await.unwrap().status(), status);
        let s = common::get_json(&client, &format!("{url}/api/submissions/{id}")).await;
        assert!(s.get("private_results").is_none());
    }
    let response = client
        .post(format!("{url}/api/admin/publish"))
        .bearer_auth(admin)
        .send()
        .await
        .unwrap();
    assert_eq!(response.status(), StatusCode::OK);

    // After: the private part's scores in the JSON routes that carry scores, and on
    // the pages that show them; the leaderboard ranks by them.
    let check_published = |url: String| {
        let client = client.clone();
        let expected_private = expected_private.clone();
        async move {
            let s = common::get_json(&client, &format!("{url}/api/submissions/{id}")).await;
            assert_eq!(s["private_results"], expected_private);
            let board = common::get_json(&client, &format!("{url}/api/leaderboard")).await;
            assert_eq!(board[0]["private_results"], expected_private);
            let benchmark = common::get_json(&client, &format!("{url}/api/benchmark")).await;
            assert_eq!(benchmark["ranked_by"], "private");
            for route in [
                "/".to_string(),
                format!("/methods/{method}"),
                format!("/submissions/{id}"),
            ] {
                let page = common::get_text(&client, &format!("{url}{route}")).await;
                assert!(page.contains("<td>100.0</td>"), "{route}: {page}");
            }
            let page = common::get_text(&client, &format!("{url}/submissions/{id}")).await;
            assert!(page.contains("Private part"));
            let page = common::get_text(&client, &format!("{url}/")).await;
            assert!(page.contains("Ranked by the private part"));
        }
    };
    check_published(url.to_string()).await;
    // Published stays published after a restart (kept in the database).
    let database = server.database_url.clone();
    drop(server);
    let server = common::start_on(&database, &clip, settings).await;
    check_published(server.url.clone()).await;
    std::fs::remove_dir_all(&dir).ok();
}
