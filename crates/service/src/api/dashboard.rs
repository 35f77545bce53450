//! The web dashboard: `GET /` (the page) and `GET /ui/{file}` (its script, styles and the
//! vendored libraries), embedded in the binary so that the server needs neither a network
//! nor a file tree at run time. The page is open like `/healthz`; everything it shows
//! comes from the REST API, with the API key the user types into it. The files are in
//! `web/`; the vendored ones are pinned in `web/vendor/packages.txt`.

use axum::extract::Path;
use axum::http::{HeaderValue, header};
use axum::response::{IntoResponse, Response};

use super::rest::ApiError;
use crate::service::ServiceError;

/// One embedded file: its path under `/ui/`, media type and bytes.
struct Asset {
    path: &'static str,
    media_type: &'static str,
    bytes: &'static [u8],
}

macro_rules! web {
    ($file:literal) => {
        include_bytes!(concat!(env!("CARGO_MANIFEST_DIR"), "/../../web/", $file))
    };
}

const INDEX: &[u8] = web!("index.html");

/// An embedded file of `web/` by its path there, with its media type.
macro_rules! asset {
    ($file:literal, $media_type:expr) => {
        Asset {
            path: $file,
            media_type: $media_type,
            bytes: web!($file),
        }
    };
}

const JS: &str = "text/javascript; charset=utf-8";
const CSS: &str = "text/css; charset=utf-8";

const ASSETS: &[Asset] = &[
    asset!("app.js", JS),
    asset!("net-view.js", JS),
    asset!("study-view.js", JS),
    asset!("app.css", CSS),
    asset!("vendor/uPlot.iife.min.js", JS),
    asset!("vendor/uPlot.min.css", CSS),
    asset!("vendor/LICENSE.uplot", "text/plain; charset=utf-8"),
    asset!("vendor/three.module.min.js", JS),
    asset!("vendor/three.core.min.js", JS),
    asset!("vendor/LICENSE.three", "text/plain; charset=utf-8"),
];

macro_rules! example {
    ($file:literal) => {
        (
            $file,
            include_bytes!(concat!(
                env!("CARGO_MANIFEST_DIR"),
                "/../../examples/",
                $file
            )) as &[u8],
        )
    };
}

/// The example jobs the page's editor offers (`/ui/examples.json` lists them, first the
/// default), served as `/ui/examples/{file}`.
const EXAMPLES: &[(&str, &[u8])] = &[
    example!("paper-18-bay.json"),
    example!("paper-18-bay-180s.json"),
    example!("paper-18-bay-gravity.json"),
    example!("paper-18-bay-net.json"),
    example!("paper-12-bay-net.json"),
    example!("paper-18-bay-gravity-plan.json"),
    example!("paper-12-bay-net-plan.json"),
];

/// Every embedded file's path under `/ui/` and size [bytes] (`index.html` as `/`).
pub fn assets() -> impl Iterator<Item = (&'static str, usize)> {
    std::iter::once(("/", INDEX.len())).chain(ASSETS.iter().map(|a| (a.path, a.bytes.len())))
}

fn respond(media_type: &'static str, bytes: &'static [u8]) -> Response {
    let mut res = bytes.into_response();
    let headers = res.headers_mut();
    headers.insert(header::CONTENT_TYPE, HeaderValue::from_static(media_type));
    // The files change with the binary: a browser asks again on each load.
    headers.insert(header::CACHE_CONTROL, HeaderValue::from_static("no-cache"));
    headers.insert(
        header::X_CONTENT_TYPE_OPTIONS,
        HeaderValue::from_static("nosniff"),
    );
    res
}

/// `GET /`: the page.
pub async fn index() -> Response {
    respond("text/html; charset=utf-8", INDEX)
}

/// `GET /ui/{file}`: one of the page's files or example jobs; 404 for any other.
pub async fn asset(Path(path): Path<String>) -> Response {
    if path == "examples.json" {
        let names: Vec<&str> = EXAMPLES.iter().map(|(name, _)| *name).collect();
        let mut res = axum::Json(names).into_response();
        res.headers_mut()
            .insert(header::CACHE_CONTROL, HeaderValue::from_static("no-cache"));
        return res;
    }
    if let Some(name) = path.strip_prefix("examples/")
        && let Some((_, bytes)) = EXAMPLES.iter().find(|(n, _)| *n == name)
    {
        return respond("application/json", bytes);
    }
    match ASSETS.iter().find(|a| a.path == path) {
        Some(a) => respond(a.media_type, a.bytes),
        None => ApiError::from(ServiceError::NotFound(format!("/ui/{path}"))).into_response(),
    }
}
