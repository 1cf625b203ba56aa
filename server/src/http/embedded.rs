//! The dashboard built into the binary (`build.rs` embeds `web/dist` in
//! release builds), served with the headers [`crate::http::web`] gives
//! files on disk: hashed assets `immutable`, everything else `no-cache`.
//! Each file is stored three ways, compressed when the binary was built:
//! brotli, gzip and as is; a request gets the best its `Accept-Encoding`
//! takes (with `Vary: Accept-Encoding`), and an `ETag` from the file's
//! SHA-256 answers a matching `If-None-Match` with `304`.

use axum::http::{header, HeaderMap, HeaderValue, Method, StatusCode, Uri};
use axum::response::{IntoResponse, Response};

/// One embedded file.
#[derive(Debug)]
pub struct Asset {
    /// Its URL path (`/index.html`, `/assets/index-….js`).
    pub path: &'static str,
    /// Quoted, as the header carries it.
    pub etag: &'static str,
    pub raw: &'static [u8],
    pub gzip: &'static [u8],
    pub brotli: &'static [u8],
}

/// The files embedded at build time; empty when none were.
pub static ASSETS: &[Asset] = include!(concat!(env!("OUT_DIR"), "/web_assets.rs"));

/// Whether this binary carries a dashboard.
pub fn present() -> bool {
    ASSETS.iter().any(|a| a.path == "/index.html")
}

/// The media type of a file, by its extension.
pub fn content_type(path: &str) -> &'static str {
    match path.rsplit('.').next().unwrap_or_default() {
        "html" => "text/html; charset=utf-8",
        "js" | "mjs" => "text/javascript; charset=utf-8",
        "css" => "text/css; charset=utf-8",
        "json" | "map" => "application/json",
        "webmanifest" => "application/manifest+json",
        "svg" => "image/svg+xml",
        "png" => "image/png",
        "ico" => "image/x-icon",
        "woff2" => "font/woff2",
        "txt" => "text/plain; charset=utf-8",
        _ => "application/octet-stream",
    }
}

/// Whether `accept` (an `Accept-Encoding` value) takes `coding` (a `q=0` refuses it).
fn accepts(accept: &str, coding: &str) -> bool {
    accept.split(',').any(|part| {
        let mut it = part.split(';');
        let name = it.next().unwrap_or_default().trim();
        let refused = it.any(|p| p.trim().strip_prefix("q=").and_then(|q| q.trim().parse::<f32>().ok()) == Some(0.0));
        (name.eq_ignore_ascii_case(coding) || name == "*") && !refused
    })
}

fn find(path: &str) -> Option<&'static Asset> {
    let path = if path.ends_with('/') { format!("{path}index.html") } else { path.to_string() };
    ASSETS.iter().find(|a| a.path == path)
}

/// Answers a GET or HEAD for `uri` from the embedded files; `None` when
/// there is no such file.
pub fn respond(method: &Method, uri: &Uri, headers: &HeaderMap) -> Option<Response> {
    let asset = find(uri.path())?;
    let hashed = asset.path.starts_with(crate::http::web::HASHED_ASSETS);
    let cache = if hashed { "public, max-age=31536000, immutable" } else { "no-cache" };
    let mut res =
        if headers.get(header::IF_NONE_MATCH).and_then(|v| v.to_str().ok()).is_some_and(|v| v.split(',').any(|t| t.trim() == asset.etag || t.trim() == "*")) {
            StatusCode::NOT_MODIFIED.into_response()
        } else {
            let accept = headers.get(header::ACCEPT_ENCODING).and_then(|v| v.to_str().ok()).unwrap_or_default();
            let (body, coding) = if accepts(accept, "br") {
                (asset.brotli, Some("br"))
            } else if accepts(accept, "gzip") {
                (asset.gzip, Some("gzip"))
            } else {
                (asset.raw, None)
            };
            let mut res = if method == Method::HEAD { ([(header::CONTENT_LENGTH, body.len().to_string())], ()).into_response() } else { body.into_response() };
            if let Some(c) = coding {
                res.headers_mut().insert(header::CONTENT_ENCODING, HeaderValue::from_static(c));
            }
            res.headers_mut().insert(header::CONTENT_TYPE, HeaderValue::from_static(content_type(asset.path)));
            res
        };
    let h = res.headers_mut();
    h.insert(header::ETAG, HeaderValue::from_static(asset.etag));
    h.insert(header::VARY, HeaderValue::from_static("accept-encoding"));
    h.insert(header::CACHE_CONTROL, HeaderValue::from_static(cache));
    Some(res)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn encodings_are_chosen_as_the_client_accepts() {
        assert!(accepts("gzip, deflate, br, zstd", "br"));
        assert!(accepts("gzip;q=1.0, br;q=0", "gzip"));
        assert!(!accepts("gzip;q=1.0, br;q=0", "br"));
        assert!(!accepts("identity", "gzip"));
        assert!(accepts("*", "gzip"));
        assert!(!accepts("", "br"));
        assert_eq!(content_type("/assets/index-abc.js"), "text/javascript; charset=utf-8");
        assert_eq!(content_type("/index.html"), "text/html; charset=utf-8");
    }
}
