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
