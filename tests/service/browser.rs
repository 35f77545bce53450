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

use crate::common::process::{Serve, ServerProcess};
use crate::common::start_test_server;

/// A `meshdeploy serve` with `workers` workers on a SQLite file of a temporary directory
/// (kept while the returned guard lives), logging warnings there.
fn dashboard_server(workers: usize) -> (tempfile::TempDir, ServerProcess) {
    let dir = tempfile::tempdir().unwrap();
    let server = Serve::new(&format!("sqlite:{}", dir.path().join("dash.db").display()))
        .workers(workers)
        .log(&dir.path().join("serve.log"), "warn")
        .spawn();
    (dir, server)
}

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
        Self::start_with(binary, test, &[]).await
    }

    /// A session whose browser also takes `extra` command-line flags.
    async fn start_with(binary: &std::path::Path, test: &str, extra: &[&str]) -> Browser {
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
        // WebGL without a GPU is SwiftShader's, which Chromium wants allowed by name.
        let mut args = vec![
            "--headless=new",
            "--no-sandbox",
            "--disable-gpu",
            "--enable-unsafe-swiftshader",
            "--disable-dev-shm-usage",
            "--window-size=1280,1100",
        ];
        args.extend_from_slice(extra);
        let capabilities = json!({
            "goog:chromeOptions": {"binary": binary, "args": args}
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
        self.save(name, self.client.screenshot().await.expect("a screenshot"));
    }

    /// A screenshot of the window scrolled to the element `selector`, at its top.
    async fn screenshot_of(&self, selector: &str, name: &str) {
        self.element(selector).await;
        self.client
            .execute(
                "document.querySelector(arguments[0]).scrollIntoView({block: 'start'});
                 return await new Promise(r => requestAnimationFrame(() => requestAnimationFrame(() => r(true))));",
                vec![Value::from(selector)],
            )
            .await
            .expect("scrolled");
        self.screenshot(name).await;
    }

    fn save(&self, name: &str, png: Vec<u8>) {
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
    let (_dir, server) = dashboard_server(2);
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
        .element(&format!("tr[data-id='{id}'] td:nth-child(3)"))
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

/// Pixels of the canvas in `selector` that are not the white background, and of those the
/// ones coloured (not grey): what a drawing left on it, read back through a 2-D canvas.
const INK: &str = "const c = document.querySelector(arguments[0]);
     const t = document.createElement('canvas'); t.width = c.width; t.height = c.height;
     const g = t.getContext('2d'); g.drawImage(c, 0, 0);
     const d = g.getImageData(0, 0, t.width, t.height).data;
     let ink = 0, colour = 0;
     for (let i = 0; i < d.length; i += 4) {
       const [r, gr, b] = [d[i], d[i + 1], d[i + 2]];
       if (r < 235 || gr < 235 || b < 235) ink++;
       if (Math.max(r, gr, b) - Math.min(r, gr, b) > 40) colour++;
     }
     return [ink, colour, t.width * t.height];";

impl Browser {
    /// [`INK`] of the canvas in `selector`: (inked, coloured, all) pixels.
    async fn ink(&self, selector: &str) -> (u64, u64, u64) {
        let v = self
            .client
            .execute(INK, vec![Value::from(selector)])
            .await
            .unwrap_or_else(|e| panic!("reading {selector}: {e}"));
        let n = |i: usize| v[i].as_u64().unwrap();
        (n(0), n(1), n(2))
    }
}

/// The paper's 12-bay net with a planned motion: the jobs list follows it live from
/// submission to `succeeded`; its page draws the net at the chosen angle (as many taut,
/// slack and truss lines as the API's state has, in colour), the tension history by group
/// (the summary's, value for value) and the phase plane in the plan's corridor; the slider
/// moves the net to another solved angle; with WebGL switched off the net is drawn on a
/// 2-D canvas instead.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_net_job_page_draws_the_net_its_group_tensions_and_the_phase_plane() {
    let Some(binary) = browser() else { return };
    let (_dir, server) = dashboard_server(1);
    let b = Browser::start(&binary, "net_job").await;

    // The list is open before the job exists: it appears and finishes without a reload.
    b.client.goto(&format!("{}/#/", server.http)).await.unwrap();
    b.until("return document.querySelector('#jobs-live')?.dataset.pages === '1'")
        .await;
    let example = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/examples/paper-12-bay-net-plan.json"
    ))
    .unwrap();
    let id = server.rest.submit(&example).await.unwrap().id;
    let status = format!("tr[data-id='{id}'] td:nth-child(3)");
    b.until(&format!(
        "return document.querySelector(\"{status}\")?.textContent === 'succeeded'"
    ))
    .await;
    let pages = b
        .eval("return Number(document.querySelector('#jobs-live').dataset.pages);")
        .await;
    assert!(
        pages.as_u64().unwrap() >= 2,
        "the stream sent {pages} pages"
    );
    b.screenshot("jobs_live").await;

    b.client
        .goto(&format!("{}/#/jobs/{id}", server.http))
        .await
        .unwrap();
    b.until("return window.meshdeploy.netView?.drawn != null")
        .await;
    let job = server.rest.job(&id).await.unwrap();
    let summary = job.summary.expect("a summary");
    let net = &summary["cable_net"];
    let groups = &net["group_tensions"];

    // The net at 90 deg, the slider's last solved angle: what the API's state holds.
    let view = b.eval("return window.meshdeploy.netView;").await;
    let renderer = view["renderer"].as_str().unwrap().to_string();
    assert!(renderer == "webgl" || renderer == "canvas", "{view}");
    let state = server
        .get_json(&format!("/v1/jobs/{id}/net?phi_deg=90"))
        .await;
    let elements = state["elements"].as_array().unwrap();
    let slack = elements.iter().filter(|e| e["taut"] == false).count() as u64;
    assert_eq!(view["drawn"]["slack"].as_u64(), Some(slack), "{view}");
    assert_eq!(
        view["drawn"]["taut"].as_u64(),
        Some(elements.len() as u64 - slack),
        "{view}"
    );
    assert_eq!(
        view["drawn"]["members"].as_u64(),
        Some(state["truss"]["members"].as_array().unwrap().len() as u64)
    );
    let (ink, colour, all) = b.ink("#net-view canvas").await;
    assert!(
        ink > all / 200 && colour > 0,
        "{renderer}: {ink} inked and {colour} coloured of {all} pixels"
    );
    b.screenshot_of("#net-section", "net_90").await;

    // The tension by group against the angle: x the solved angles in degrees, each group's
    // largest tension.
    b.eval("const s = document.querySelector('#x-axis'); s.value = 'phi'; s.dispatchEvent(new Event('change')); return true;")
        .await;
    let plot = b
        .eval("return window.meshdeploy.plots['net-tension'].data;")
        .await;
    let phi: Vec<f64> = serde_json::from_value(groups["phi"].clone()).unwrap();
    let x: Vec<f64> = serde_json::from_value(plot[0].clone()).unwrap();
    assert_eq!(x.len(), phi.len());
    for (a, p) in x.iter().zip(&phi) {
        assert!((a - p.to_degrees()).abs() <= 1e-12 * a.abs().max(1.0));
    }
    for (g, group) in groups["groups"].as_array().unwrap().iter().enumerate() {
        let drawn: Vec<f64> = serde_json::from_value(plot[1 + 2 * g].clone()).unwrap();
        let max: Vec<f64> = serde_json::from_value(group["max_tension"].clone()).unwrap();
        assert_eq!(drawn, max, "{}", group["group"]);
    }

    // The phase plane: the corridor's bounds and the planned speed, in deg/s.
    let phase = b.eval("return window.meshdeploy.plots.phase.data;").await;
    let corridor = &summary["plan"]["corridor"];
    let cx: Vec<f64> = serde_json::from_value(corridor["phi_deg"].clone()).unwrap();
    let px: Vec<f64> = serde_json::from_value(phase[0].clone()).unwrap();
    for v in &cx {
        assert!(px.contains(v), "corridor angle {v} on the plot");
    }
    let at = px.iter().position(|v| *v == cx[cx.len() / 2]).unwrap();
    assert_eq!(
        phase[2][at],
        corridor["speed_max_deg"][cx.len() / 2],
        "the corridor's greatest speed"
    );
    b.screenshot_of("#plot-phase", "phase_plane").await;
    b.screenshot_of("#plot-net-tension", "net_tension").await;

    // The slider's first position: the lowest solved angle, another state of the net.
    b.eval(
        "const s = document.querySelector('#net-phi'); s.value = '0';
         s.dispatchEvent(new Event('input')); return true;",
    )
    .await;
    let lowest = phi[0].to_degrees();
    b.until(&format!(
        "return Math.abs(window.meshdeploy.netView.drawn.phi_deg - {lowest}) < 1e-9"
    ))
    .await;
    let low = server
        .get_json(&format!("/v1/jobs/{id}/net?phi_deg={lowest}"))
        .await;
    let slack_low = low["slack_elements"].as_u64().unwrap();
    let view = b.eval("return window.meshdeploy.netView.drawn;").await;
    assert_eq!(view["slack"].as_u64(), Some(slack_low), "{view}");
    let info = b.element("#net-info").await.text().await.unwrap();
    assert!(info.contains(&format!("{slack_low} slack")), "{info}");
    b.screenshot_of("#net-section", "net_lowest").await;

    // From the keyboard: the focused view turns with an arrow key and draws again.
    let before = b.ink("#net-view canvas").await;
    let canvas = b.element("#net-view canvas").await;
    canvas
        .send_keys(&fantoccini::key::Key::Right.to_string())
        .await
        .unwrap();
    canvas
        .send_keys(&fantoccini::key::Key::Right.to_string())
        .await
        .unwrap();
    let yaw = b.eval("return window.meshdeploy.netView.view.yaw;").await;
    assert!(
        (yaw.as_f64().unwrap() - 0.4).abs() < 1e-9,
        "turned by 2 x 0.1 rad: {yaw}"
    );
    assert_ne!(b.ink("#net-view canvas").await, before, "drawn turned");

    // On a phone's width the page reflows: nothing wider than the window.
    b.client.set_window_size(390, 844).await.unwrap();
    tokio::time::sleep(Duration::from_millis(500)).await;
    let wide = b
        .eval(
            "return [...document.querySelectorAll('body *')]
                 .filter(e => e.getBoundingClientRect().right > window.innerWidth + 0.5)
                 .filter(e => !e.closest('.table-wrap'))
                 .map(e => `${e.tagName}#${e.id}.${e.className}: ${e.getBoundingClientRect().right}`)
                 .slice(0, 10);",
        )
        .await;
    assert_eq!(wide, json!([]), "wider than the {} px window", 390);
    b.screenshot("net_job_phone").await;
    assert_eq!(b.page_errors().await, Vec::<String>::new());
    b.close().await;

    // Without WebGL: the same net on a 2-D canvas.
    let b = Browser::start_with(&binary, "net_canvas", &["--disable-webgl"]).await;
    b.client
        .goto(&format!("{}/#/jobs/{id}", server.http))
        .await
        .unwrap();
    b.until("return window.meshdeploy.netView?.drawn != null")
        .await;
    let view = b.eval("return window.meshdeploy.netView;").await;
    assert_eq!(view["renderer"], "canvas", "{view}");
    let (ink, colour, all) = b.ink("#net-view canvas").await;
    assert!(ink > all / 200 && colour > 0, "{ink} {colour} {all}");
    b.screenshot_of("#net-section", "net_canvas").await;
    assert_eq!(b.page_errors().await, Vec::<String>::new());
    b.close().await;
}

/// A two-axis study: its page follows it to `done`, tabulates every point (sortable by a
/// column, a row opening its job from the keyboard), and maps the first metric with one
/// cell per grid point and the feasible region outlined; two of its jobs overlaid on the
/// compare page are their series.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_study_page_tabulates_and_maps_a_study_and_jobs_compare() {
    let Some(binary) = browser() else { return };
    let (_dir, server) = dashboard_server(2);
    let mut study: Value = serde_json::from_str(
        &std::fs::read_to_string(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/examples/study-paper-duration.json"
        ))
        .unwrap(),
    )
    .unwrap();
    // A 3 x 3 grid of the example's axes, from a short to a long deployment.
    study["axes"][0]["range"] = json!([1000, 10000]);
    study["axes"][0]["steps"] = json!(3);
    assert_eq!(study["axes"][1]["values"], json!([0.5, 1.0, 2.0]));
    let accepted = server.rest.submit_study(&study.to_string()).await.unwrap();
    let id = accepted["id"].as_str().unwrap().to_string();
    let b = Browser::start(&binary, "study").await;
    b.client
        .goto(&format!("{}/#/studies/{id}", server.http))
        .await
        .unwrap();
    b.until("return document.querySelector('#study-state')?.textContent === 'done'")
        .await;
    let done = server.rest.study(&id).await.unwrap();
    let points = done["points"].as_u64().unwrap();
    assert_eq!(points, 9);
    b.until("return window.meshdeploy.studyMap != null").await;
    let map = b.eval("return window.meshdeploy.studyMap;").await;
    assert_eq!(map["cells"].as_u64(), Some(points), "{map}");
    let rows = b
        .eval("return document.querySelectorAll('#study-table tbody tr').length;")
        .await;
    assert_eq!(rows.as_u64(), Some(points));
    // The heatmap's outline and frontier on a grid whose answer is known: 3 x 3 points,
    // feasible where x >= 2 (a 2 x 3 block: 10 cell sides on its outline), and a frontier
    // along x crossing at 1.5 on each of the 3 lines (one chain of 3 points).
    let drawn = b
        .eval(
            "return import('/ui/study-view.js').then(m => {
             const rows = [];
             for (const x of [1, 2, 3]) for (const y of [10, 20, 30])
               rows.push({index: rows.length, kind: 'grid', x, y, f: x * y, ok: x >= 2,
                          status: 'succeeded'});
             const frontier = {axis: 'x', metric: 'ok', tolerance: 0.1, lines: [10, 20, 30]
               .map(y => ({fixed: [null, y], crossings: [{below: 1, above: 2, estimate: 1.5,
                           from: false, to: true, converged: true}]}))};
             const layout = {axes: [{path: 'x', scale: 'linear'}, {path: 'y', scale: 'log'}],
                             grid: true, columns: ['f', 'ok'], feasible_when: ['ok']};
             return m.heatmap(document.createElement('div'), {rows, layout, frontier,
               metric: 'f', feasible: r => r.ok === true, onOpen: () => {}, fmt: String});
             });",
        )
        .await;
    assert_eq!(
        drawn,
        json!({"cells": 9, "outline": 10, "frontierPoints": 3}),
        "{drawn}"
    );

    // The best points of the ranking, best first, as links.
    let best = b.element("#study-best").await.text().await.unwrap();
    let top = &done["ranking"]["points"][0];
    assert!(
        best.contains(&format!("point {}", top["index"])) && !best.contains("http"),
        "{best}"
    );
    b.screenshot("study").await;
    b.screenshot_of("#study-map", "study_map").await;

    // Sorted by the peak force, descending: the first row is the largest.
    let metric = "summary.peak_driving_force.value";
    let table: Value =
        serde_json::from_slice(&server.rest.study_table(&id, "json").await.unwrap()).unwrap();
    let table_rows = table["rows"].as_array().unwrap();
    let largest = table_rows
        .iter()
        .max_by(|a, b| {
            a[metric]
                .as_f64()
                .unwrap()
                .total_cmp(&b[metric].as_f64().unwrap())
        })
        .unwrap();
    for _ in 0..2 {
        b.element(&format!("th button[data-key='{metric}']"))
            .await
            .click()
            .await
            .unwrap();
    }
    let first = b
        .eval("return Number(document.querySelector('#study-table tbody tr').dataset.index);")
        .await;
    assert_eq!(first, largest["index"]);
    // Enter on a focused row opens its job.
    b.eval(
        "const r = document.querySelector('#study-table tbody tr'); r.focus();
         r.dispatchEvent(new KeyboardEvent('keydown', {key: 'Enter'})); return true;",
    )
    .await;
    let job = largest["job_id"].as_str().unwrap();
    b.until(&format!("return location.hash === '#/jobs/{job}'"))
        .await;
    b.element("#verdict").await;

    // Two of its jobs, ticked in the list and compared: each curve is its job's force.
    let (a, c) = (
        table_rows[0]["job_id"].as_str().unwrap(),
        table_rows[8]["job_id"].as_str().unwrap(),
    );
    b.client.goto(&format!("{}/#/", server.http)).await.unwrap();
    for j in [a, c] {
        b.element(&format!("input[data-compare='{j}']"))
            .await
            .click()
            .await
            .unwrap();
    }
    b.element("#compare-selected").await.click().await.unwrap();
    b.until("return window.meshdeploy.plots?.compare != null")
        .await;
    let data = b.eval("return window.meshdeploy.plots.compare.data;").await;
    let x: Vec<f64> = serde_json::from_value(data[0].clone()).unwrap();
    for (k, j) in [a, c].iter().enumerate() {
        let series = server.rest.series(j).await.unwrap();
        let (t, f) = (
            series.f64("t").unwrap(),
            series.f64("driving_force").unwrap(),
        );
        let drawn = data[k + 1].as_array().unwrap();
        for (ti, fi) in t.iter().zip(f) {
            let at = x.iter().position(|v| v == ti).unwrap();
            assert_eq!(drawn[at].as_f64(), Some(*fi), "{j} at t = {ti}");
        }
    }
    b.screenshot("compare").await;
    assert_eq!(b.page_errors().await, Vec::<String>::new());
    b.close().await;
}
