//! A real browser on the benchmark server: headless Chromium (Debian's `chromium` and
//! `chromium-driver`, installed by `scripts/install-deps.sh test`), driven over
//! WebDriver, registers a method, uploads its predictions file through the form, and
//! finds its row on the leaderboard. The screenshot of that page goes to
//! `$MROI_SCREENSHOT` when set (docs/server-leaderboard.png was made so).

mod common;

use fantoccini::{ClientBuilder, Locator};
use maritime_roi::DetectorKind;
use std::net::TcpListener;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

struct Driver(Child);

impl Drop for Driver {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// Starts chromedriver on a free port; returns it and its URL once it answers.
fn chromedriver() -> (Driver, String) {
    let program = std::env::var("MROI_CHROMEDRIVER").unwrap_or_else(|_| "chromedriver".into());
    let port = TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let child = Command::new(&program)
        .arg(format!("--port={port}"))
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap_or_else(|e| {
            panic!(
                "cannot start {program} ({e}): install Debian's chromium and chromium-driver \
                 (scripts/install-deps.sh test does), or set MROI_CHROMEDRIVER"
            )
        });
    let driver = Driver(child);
    let start = Instant::now();
    while std::net::TcpStream::connect(("127.0.0.1", port)).is_err() {
        assert!(
            start.elapsed() < Duration::from_secs(20),
            "chromedriver did not start"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    (driver, format!("http://127.0.0.1:{port}"))
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_browser_registers_uploads_and_sees_its_row_on_the_leaderboard() {
    let dir = common::temp_dir("server-browser");
    let detectors = [
        DetectorKind::FrameDiff,
        DetectorKind::MeanFilter,
        DetectorKind::Gmm,
        DetectorKind::Autoencoder,
    ];
    let (clip, files) = common::benchmark(&dir, &detectors);
    let server = common::start(&common::Engine::Sqlite, &dir, &clip, |_| {}).await;
    let url = server.url.clone();

    // The classical detectors arrive through the API first, so the board has rows.
    let http = reqwest::Client::new();
    for (name, file) in &files[..3] {
        let (method, token) = common::register(&http, &url, name).await;
        let status = common::upload(&http, &url, method, Some(&token), file)
            .await
            .status();
        assert_eq!(status, reqwest::StatusCode::ACCEPTED);
    }
    let (name, file) = &files[3];
    let path = dir.join("autoencoder-rois.jsonl");
    std::fs::write(&path, file).unwrap();

    let (_driver, driver_url) = chromedriver();
    let mut capabilities = serde_json::Map::new();
    capabilities.insert(
        "goog:chromeOptions".into(),
        serde_json::json!({"args": ["--headless=new", "--no-sandbox", "--disable-gpu",
                                    "--disable-dev-shm-usage", "--window-size=1100,760"]}),
    );
    let browser = ClientBuilder::new(hyper_util::client::legacy::connect::HttpConnector::new())
        .capabilities(capabilities)
        .connect(&driver_url)
        .await
        .expect("a WebDriver session of headless Chromium");

    // Register.
    browser.goto(&format!("{url}/register")).await.unwrap();
    let method_name = format!("{name} (built-in model)");
    browser
        .find(Locator::Id("name"))
        .await
        .unwrap()
        .send_keys(&method_name)
        .await
        .unwrap();
    browser
        .find(Locator::Id("description"))
        .await
        .unwrap()
        .send_keys("The library's autoencoder with its built-in model, library defaults.")
        .await
        .unwrap();
    browser
        .find(Locator::Id("register"))
        .await
        .unwrap()
        .click()
        .await
        .unwrap();
    // The method's own page, once the browser has followed the redirect (finding the
    // old page's heading first would race the navigation).
    browser
        .wait()
        .at_most(Duration::from_secs(20))
        .for_element(Locator::XPath(&format!("//h1[text()='{method_name}']")))
        .await
        .unwrap();
    // The page that registration answers with shows the method's token, once.
    let token = browser
        .find(Locator::Id("token"))
        .await
        .unwrap()
        .text()
        .await
        .unwrap();
    assert!(token.starts_with(mroi_server::token::PREFIX), "{token}");

    // Upload through the form: pick the method, attach the file.
    browser.goto(&format!("{url}/upload")).await.unwrap();
    browser
        .find(Locator::XPath(&format!(
            "//select[@id='method']/option[text()='{method_name}']"
        )))
        .await
        .unwrap()
        .click()
        .await
        .unwrap();
    browser
        .find(Locator::Id("token"))
        .await
        .unwrap()
        .send_keys(&token)
        .await
        .unwrap();
    browser
        .find(Locator::Id("predictions"))
        .await
        .unwrap()
        .send_keys(path.to_str().unwrap())
        .await
        .unwrap();
    browser
        .find(Locator::Id("upload"))
        .await
        .unwrap()
        .click()
        .await
        .unwrap();
    browser
        .wait()
        .at_most(Duration::from_secs(20))
        .for_element(Locator::XPath("//h1[starts-with(text(), 'Submission ')]"))
        .await
        .unwrap();
    let landed = browser.current_url().await.unwrap();
    assert!(landed.path().starts_with("/submissions/"), "{landed}");

    // The leaderboard gets the row once the worker has scored it.
    let row = format!("//table[@id='leaderboard']//tr[td/a[text()='{method_name}']]");
    let start = Instant::now();
    let cells = loop {
        browser.goto(&format!("{url}/")).await.unwrap();
        if let Ok(found) = browser.find(Locator::XPath(&row)).await {
            break found.find_all(Locator::Css("td")).await.unwrap();
        }
        assert!(
            start.elapsed() < Duration::from_secs(30),
            "no leaderboard row"
        );
        tokio::time::sleep(Duration::from_millis(200)).await;
    };
    let mut texts = Vec::new();
    for cell in &cells {
        texts.push(cell.text().await.unwrap());
    }
    // #, method, R@1, R@2, R@5, AR, boxes per frame, submitted: the scores the API has.
    let board: serde_json::Value = common::get_json(&http, &format!("{url}/api/leaderboard")).await;
    let mine = board
        .as_array()
        .unwrap()
        .iter()
        .find(|s| s["method"] == method_name.as_str())
        .expect("the row in the JSON leaderboard too");
    assert_eq!(board.as_array().unwrap().len(), 4);
    assert_eq!(texts[1], method_name);
    assert_eq!(
        texts[4],
        format!("{:.1}", 100.0 * mine["results"]["R@5"].as_f64().unwrap())
    );
    assert_eq!(
        texts[5],
        format!("{:.1}", 100.0 * mine["results"]["AR"].as_f64().unwrap())
    );

    let png = browser.screenshot().await.unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
    let out = std::env::var("MROI_SCREENSHOT")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|_| dir.join("leaderboard.png"));
    std::fs::write(&out, &png).unwrap();
    browser.close().await.unwrap();
    std::fs::remove_dir_all(&dir).ok();
}
