//! The dashboard in a real browser: headless Chromium driven over WebDriver
//! (chromedriver) against a real `meshdeploy serve` on port 0. The tests run when
//! `MESHDEPLOY_TEST_BROWSER` names the browser binary (`.ci/run` installs Debian's
//! chromium and chromium-driver and sets it); set but missing, they fail. chromedriver is
//! `MESHDEPLOY_TEST_CHROMEDRIVER`, by default `chromedriver` on the `PATH`. Each test
//! saves screenshots under `target/tmp/browser/` for review.

use std::net::TcpListener;
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use fantoccini::{Client, ClientBuilder, Locator};
use serde_json::{Value, json};

use crate::common::process::Serve;
use crate::common::start_test_server;

/// How long a page may take to show what a test waits for.
const PAGE_LIMIT: Duration = Duration::from_secs(60);

/// The browser binary, or `None` (the test skips) when the variable is not set.
fn browser() -> Option<PathBuf> {
    let path = PathBuf::from(crate::common::configured(
        "MESHDEPLOY_TEST_BROWSER",
        "browser test skipped",
    )?);
    assert!(
        path.is_file(),
        "MESHDEPLOY_TEST_BROWSER names {}, which does not exist",
        path.display()
    );
    Some(path)
}

/// A chromedriver on a free port and a headless browser session through it; both end
/// when dropped (the session by [`Browser::close`]).
struct Browser {
    driver: Child,
    client: Client,
    shots: PathBuf,
}

impl Browser {
    async fn start(binary: &std::path::Path, test: &str) -> Browser {
        let chromedriver = std::env::var_os("MESHDEPLOY_TEST_CHROMEDRIVER")
            .unwrap_or_else(|| "chromedriver".into());
        let port = TcpListener::bind("127.0.0.1:0")
            .and_then(|l| l.local_addr())
            .expect("a free port")
            .port();
        let driver = Command::new(&chromedriver)
            .arg(format!("--port={port}"))
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap_or_else(|e| panic!("starting {}: {e}", chromedriver.to_string_lossy()));
        let capabilities = json!({
            "goog:chromeOptions": {
                "binary": binary,
                "args": ["--headless=new", "--no-sandbox", "--disable-gpu",
                         "--disable-dev-shm-usage", "--window-size=1280,1100"]
            }
        });
        let Value::Object(capabilities) = capabilities else {
            unreachable!("a JSON object literal")
        };
        let url = format!("http://127.0.0.1:{port}");
        let started = Instant::now();
        let client = loop {
            let connector = hyper_util::client::legacy::connect::HttpConnector::new();
            match ClientBuilder::new(connector)
                .capabilities(capabilities.clone())
                .connect(&url)
                .await
            {
                Ok(client) => break client,
                Err(e) if started.elapsed() < Duration::from_secs(20) => {
                    let _ = e;
                    tokio::time::sleep(Duration::from_millis(100)).await;
                }
                Err(e) => panic!("no WebDriver session at {url}: {e}"),
            }
        };
        let shots = PathBuf::from(env!("CARGO_TARGET_TMPDIR"))
            .join("browser")
            .join(test);
        std::fs::create_dir_all(&shots).expect("the screenshot directory");
        Browser {
            driver,
            client,
            shots,
        }
    }

    /// Waits for the CSS `selector`, for at most [`PAGE_LIMIT`].
    async fn element(&self, selector: &str) -> fantoccini::elements::Element {
        self.client
            .wait()
            .at_most(PAGE_LIMIT)
            .for_element(Locator::Css(selector))
            .await
            .unwrap_or_else(|e| panic!("no {selector} within {PAGE_LIMIT:?}: {e}"))
    }

    /// Evaluates `script` (a function body) in the page.
    async fn eval(&self, script: &str) -> Value {
        self.client
            .execute(script, vec![])
            .await
            .unwrap_or_else(|e| panic!("{script}: {e}"))
    }

    /// Waits until `script` answers `true`.
    async fn until(&self, script: &str) {
        let started = Instant::now();
        while self.eval(script).await != Value::Bool(true) {
            assert!(
                started.elapsed() < PAGE_LIMIT,
                "not within {PAGE_LIMIT:?}: {script}"
            );
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
    }

    async fn screenshot(&self, name: &str) {
        let png = self.client.screenshot().await.expect("a screenshot");
        assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n", "a PNG");
        std::fs::write(self.shots.join(format!("{name}.png")), png).expect("saving it");
    }

    /// The errors the page caught (its banner's list); none in a passing test.
    async fn page_errors(&self) -> Vec<String> {
        serde_json::from_value(self.eval("return window.meshdeploy.errors;").await)
            .expect("a list of strings")
    }

    async fn close(mut self) {
        let _ = self.client.clone().close().await;
        let _ = self.driver.kill();
        let _ = self.driver.wait();
    }
}

/// Submits the paper's example from the editor (after a bad field, shown at the field),
/// follows the job to its result and checks the page against the API: the verdict text,
/// every plot holding as many points as the series, no error on the page.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_editor_submits_the_paper_example_and_the_job_page_shows_its_result() {
    let Some(binary) = browser() else { return };
    let dir = tempfile::tempdir().unwrap();
    let server = Serve::new(&format!("sqlite:{}", dir.path().join("dash.db").display()))
        .workers(2)
        .log(&dir.path().join("serve.log"), "warn")
        .spawn();
    let b = Browser::start(&binary, "editor_and_job").await;

    b.client
        .goto(&format!("{}/#/new", server.http))
        .await
        .unwrap();
    b.until("return document.querySelector('#job-json')?.value.includes('\"bays\": 18') === true")
        .await;
    // The form shows the example's fields.
    let bays = b.element("#field-truss\\.bays").await;
    assert_eq!(bays.prop("value").await.unwrap().as_deref(), Some("18"));

    // An odd number of bays: the API's error beside the field, nothing submitted.
    bays.clear().await.unwrap();
    bays.send_keys("7").await.unwrap();
    b.element("#submit-job").await.click().await.unwrap();
    b.until("return document.querySelector('#error-truss\\\\.bays').textContent.length > 0")
        .await;
    let error = b.element("#error-truss\\.bays").await.text().await.unwrap();
    assert!(
        error.contains("truss.bays") && error.contains("even number"),
        "{error}"
    );
    // Beside the field: just below its input, in the same column.
    let gap = b
        .eval(
            "const i = document.querySelector('#field-truss\\\\.bays').getBoundingClientRect();
             const e = document.querySelector('#error-truss\\\\.bays').getBoundingClientRect();
             return [e.top - i.bottom, e.left - i.left];",
        )
        .await;
    let (below, left) = (gap[0].as_f64().unwrap(), gap[1].as_f64().unwrap());
    assert!((0.0..=12.0).contains(&below) && left.abs() <= 1.0, "{gap}");
    b.screenshot("field_error").await;
    assert_eq!(
        server
            .rest
            .list(&Default::default())
            .await
            .unwrap()
            .jobs
            .len(),
        0,
        "the refused job is not a job"
    );

    // Corrected: submitted, followed live to its result.
    bays.clear().await.unwrap();
    bays.send_keys("18").await.unwrap();
    b.element("#submit-job").await.click().await.unwrap();
    b.until("return location.hash.startsWith('#/jobs/')").await;
    let verdict = b.element("#verdict").await.text().await.unwrap();
    let hash = b.eval("return location.hash;").await;
    let id = hash
        .as_str()
        .unwrap()
        .trim_start_matches("#/jobs/")
        .to_string();
    let job = server.rest.job(&id).await.unwrap();
    let summary = job.summary.expect("a succeeded job's summary");
    assert_eq!(verdict, summary["feasibility"]["verdict"].as_str().unwrap());
    assert_eq!(
        job.name.as_deref(),
        Some("paper 18-bay, 10000 s (Sect. 4.1, Fig. 8)"),
        "the example as loaded"
    );
    let samples = job.samples.expect("samples") as u64;
    assert_eq!(samples, 1001);
    // Every plot holds every sample of every curve it draws.
    let lengths = b
        .eval(
            "return Object.fromEntries(Object.entries(window.meshdeploy.plots)
                 .map(([k, u]) => [k, u.data.map(d => d.length)]));",
        )
        .await;
    let plots = lengths.as_object().unwrap();
    assert_eq!(
        plots.keys().collect::<Vec<_>>(),
        ["angle", "energy", "force"],
        "{lengths}"
    );
    for (name, columns) in plots {
        for n in columns.as_array().unwrap() {
            assert_eq!(n.as_u64(), Some(samples), "{name}: {lengths}");
        }
    }
    // The force plot's curve is the series' driving force, value for value.
    let series = server.rest.series(&id).await.unwrap();
    let drawn: Vec<f64> = serde_json::from_value(
        b.eval("return window.meshdeploy.plots.force.data[1];")
            .await,
    )
    .unwrap();
    assert_eq!(drawn, series.f64("driving_force").unwrap());
    b.screenshot("job").await;

    // Against the angle: the x values are the series' angles in degrees.
    b.eval("const s = document.querySelector('#x-axis'); s.value = 'phi'; s.dispatchEvent(new Event('change')); return true;")
        .await;
    let x: Vec<f64> = serde_json::from_value(
        b.eval("return window.meshdeploy.plots.force.data[0];")
            .await,
    )
    .unwrap();
    let phi = series.f64("phi").unwrap();
    assert_eq!(x.len(), phi.len());
    for (a, p) in x.iter().zip(phi) {
        assert!(
            (a - p.to_degrees()).abs() <= 1e-12 * a.abs().max(1.0),
            "{a} vs {p} rad"
        );
    }
    b.screenshot("job_against_angle").await;

    // The jobs list has it, succeeded.
    b.client.goto(&format!("{}/#/", server.http)).await.unwrap();
    let row = b
        .element(&format!("tr[data-id='{id}'] td:nth-child(2)"))
        .await;
    assert_eq!(row.text().await.unwrap(), "succeeded");
    b.screenshot("jobs").await;

    assert_eq!(b.page_errors().await, Vec::<String>::new());
    b.close().await;
}

/// The page and its files come from the binary, each with its media type; the page's
/// own files and libraries stay under 500 kB gzipped; an unknown file is a 404 problem.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_page_and_its_files_are_served_from_the_binary() {
    use std::io::Write;
    let s = start_test_server(|_| {}).await;
    let mut gzipped = 0usize;
    let mut paths = Vec::new();
    for (path, size) in meshdeploy::api::dashboard::assets() {
        let url = if path == "/" {
            format!("{}/", s.http)
        } else {
            format!("{}/ui/{path}", s.http)
        };
        // Identity: the bytes as embedded.
        let res = s
            .raw
            .get(&url)
            .header("accept-encoding", "identity")
            .send()
            .await
            .unwrap();
        assert_eq!(res.status(), 200, "{path}");
        let media = res.headers()["content-type"].to_str().unwrap().to_string();
        let want = match path.rsplit('.').next() {
            Some("js") => "text/javascript; charset=utf-8",
            Some("css") => "text/css; charset=utf-8",
            _ if path == "/" => "text/html; charset=utf-8",
            _ => "text/plain; charset=utf-8",
        };
        assert_eq!(media, want, "{path}");
        let body = res.bytes().await.unwrap();
        assert_eq!(body.len(), size, "{path}");
        let mut gz = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::default());
        gz.write_all(&body).unwrap();
        gzipped += gz.finish().unwrap().len();
        paths.push(path);
    }
    assert!(paths.contains(&"vendor/uPlot.iife.min.js") && paths.contains(&"app.js"));
    assert!(gzipped < 500_000, "{gzipped} bytes gzipped");
    let text = |path: String| {
        let (raw, url) = (s.raw.clone(), format!("{}{path}", s.http));
        async move { raw.get(url).send().await.unwrap().text().await.unwrap() }
    };
    // The page names every file it loads, and each is one of the embedded files.
    let page = text("/".into()).await;
    for linked in page.split('"').filter(|w| w.starts_with("/ui/")) {
        assert!(paths.contains(&&linked[4..]), "{linked}");
    }
    // The examples of the editor: the list, and each byte for byte its file in
    // `examples/`.
    let (code, list) = s.get("/ui/examples.json").await;
    assert_eq!(code, 200);
    let list = list.as_array().unwrap().clone();
    assert_eq!(list[0], "paper-18-bay.json");
    for name in list.iter().map(|n| n.as_str().unwrap()) {
        let disk =
            std::fs::read_to_string(format!("{}/examples/{name}", env!("CARGO_MANIFEST_DIR")))
                .unwrap();
        assert_eq!(text(format!("/ui/examples/{name}")).await, disk, "{name}");
    }
    let (code, problem) = s.get("/ui/nope.js").await;
    assert_eq!(code, 404);
    assert_eq!(problem["type"], "urn:meshdeploy:problem:not-found");
    s.stop().await;
}
