//! The browser dashboard: the files that `npm --prefix web run build` writes
//! to `web/dist`, served at `/` next to the API (there is no second server).
//! Vite names every bundled asset by its content hash (`/assets/index-…js`):
//! those are `immutable` for a year, since a rebuild gives new names. Every
//! other file (`index.html`, which names the current assets) is `no-cache`,
//! so a rebuilt dashboard shows at the next load (ServeDir revalidates with
//! Last-Modified). The router compresses responses (gzip or brotli, as the
//! browser accepts). When the dashboard has not been built, `/` says how to
//! build it instead of a bare 404.
//!
//! A release binary carries the dashboard itself ([`crate::http::embedded`]);
//! [`Dashboard::choose`] picks the files: `--web-dir` when given, else the
//! embedded ones, else (a development build) the source tree's `web/dist`.

use axum::http::{header, HeaderValue, StatusCode, Uri};
use axum::response::{Html, IntoResponse, Response};
use std::path::{Path, PathBuf};
use tower_http::services::ServeDir;

/// Where the dashboard's files come from.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Dashboard {
    /// A directory (`--web-dir`, or the source tree's `web/dist`).
    Dir(PathBuf),
    /// The files built into this binary.
    Embedded,
}

/// The source tree's built dashboard, for a development build.
pub const SOURCE_DIST: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../web/dist");

impl Dashboard {
    /// `web_dir` when given; else the embedded files when this binary has
    /// them; else [`SOURCE_DIST`].
    pub fn choose(web_dir: Option<&Path>) -> Self {
        match web_dir {
            Some(d) => Self::Dir(d.to_path_buf()),
            None if crate::http::embedded::present() => Self::Embedded,
            None => Self::Dir(PathBuf::from(SOURCE_DIST)),
        }
    }
}

/// A service for every path the API does not route.
pub fn service(dashboard: &Dashboard) -> axum::routing::MethodRouter {
    match dashboard {
        Dashboard::Dir(dir) => dir_service(dir),
        Dashboard::Embedded => axum::routing::get(|method: axum::http::Method, uri: Uri, headers: axum::http::HeaderMap| async move {
            crate::http::embedded::respond(&method, &uri, &headers).unwrap_or_else(|| missing(&uri))
        }),
    }
}

fn dir_service(dir: &Path) -> axum::routing::MethodRouter {
    let missing_dir: PathBuf = dir.to_path_buf();
    let files = ServeDir::new(dir).append_index_html_on_directories(true).fallback(axum::routing::any(move |uri: Uri| {
        let dir = missing_dir.clone();
        async move { not_found(&dir, &uri) }
    }));
    axum::routing::get_service(files).layer(axum::middleware::map_response(cache_control))
}

/// Where Vite puts the hashed assets.
pub const HASHED_ASSETS: &str = "/assets/";

/// `immutable` for a hashed asset that was found, `no-cache` for the rest.
async fn cache_control(uri: Uri, mut res: Response) -> Response {
    let hashed = uri.path().starts_with(HASHED_ASSETS) && res.status().is_success();
    let value = if hashed { "public, max-age=31536000, immutable" } else { "no-cache" };
    res.headers_mut().insert(header::CACHE_CONTROL, HeaderValue::from_static(value));
    res
}

/// `text` safe inside HTML element content and attribute values.
pub fn escape(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    for c in text.chars() {
        match c {
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '&' => out.push_str("&amp;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&#39;"),
            c => out.push(c),
        }
    }
    out
}

fn not_found(dir: &Path, uri: &Uri) -> Response {
    if !dir.join("index.html").is_file() {
        let body = format!(
            "<!doctype html><title>AROS dashboard not built</title><h1>The AROS dashboard has not been built</h1>\
             <p>No <code>index.html</code> in <code>{}</code>. Build it with <code>npm --prefix web ci &amp;&amp; npm --prefix web run build</code> \
             (<code>scripts/run.sh</code> does this), or point <code>--web-dir</code> / <code>AROS_WEB_DIR</code> at a built dashboard. \
             The API is up at <a href=\"/api/openapi.json\">/api/openapi.json</a>.</p>",
            escape(&dir.display().to_string())
        );
        return (StatusCode::SERVICE_UNAVAILABLE, Html(body)).into_response();
    }
    missing(uri)
}

/// The dashboard's 404 page.
fn missing(uri: &Uri) -> Response {
    let page = format!("<!doctype html><title>Not found</title><p>Nothing at <code>{}</code>. <a href=\"/\">Dashboard</a></p>", escape(uri.path()));
    let mut res = (StatusCode::NOT_FOUND, Html(page)).into_response();
    res.headers_mut().insert(header::CACHE_CONTROL, HeaderValue::from_static("no-cache"));
    res
}
