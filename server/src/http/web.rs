//! The browser dashboard: the files that `npm --prefix web run build` writes
//! to `web/dist`, served at `/` next to the API (there is no second server).
//! Vite names every bundled asset by its content hash (`/assets/index-…js`):
//! those are `immutable` for a year, since a rebuild gives new names. Every
//! other file (`index.html`, which names the current assets) is `no-cache`,
//! so a rebuilt dashboard shows at the next load (ServeDir revalidates with
//! Last-Modified). The router compresses responses (gzip or brotli, as the
//! browser accepts). When the dashboard has not been built, `/` says how to
//! build it instead of a bare 404.

use axum::http::{header, HeaderValue, StatusCode, Uri};
use axum::response::{Html, IntoResponse, Response};
use std::path::{Path, PathBuf};
use tower_http::services::ServeDir;

/// A service for every path the API does not route.
pub fn service(dir: &Path) -> axum::routing::MethodRouter {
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
    (
        StatusCode::NOT_FOUND,
        Html(format!("<!doctype html><title>Not found</title><p>Nothing at <code>{}</code>. <a href=\"/\">Dashboard</a></p>", escape(uri.path()))),
    )
        .into_response()
}
