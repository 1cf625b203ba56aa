//! How the dashboard's files are served: compressed when the browser
//! accepts it, hashed assets cached as immutable, the page itself
//! revalidated. An in-process `aros-server` on loopback, over a built
//! dashboard laid out as Vite writes it.

use aros_server::{build_app, Config};
use std::time::Duration;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_bundle_is_compressed_and_hashed_assets_are_immutable() {
    let dir = tempfile::Builder::new().prefix("aros-serving-").tempdir().unwrap();
    let web = dir.path().join("dist");
    std::fs::create_dir_all(web.join("assets")).unwrap();
    std::fs::write(web.join("index.html"), "<!doctype html><script type=module src=/assets/index-3f2a9c.js></script>").unwrap();
    let js = "export const chart = () => 'a line of JavaScript that repeats';\n".repeat(400);
    std::fs::write(web.join("assets/index-3f2a9c.js"), &js).unwrap();
    let config = Config {
        db: dir.path().join("aros.db").to_string_lossy().into(),
        listen: "127.0.0.1:0".into(),
        admin_token: Some("aros_op_serving".into()),
        admin_password: None,
        demo: false,
        demo_robots: 0,
        time_scale: 1.0,
        max_connections: 64,
        web_dir: Some(web),
        log_format: Default::default(),
        tls_cert: None,
        tls_key: None,
        metrics_listen: None,
    };
    let (app, _, state) = build_app(&config).await.unwrap();
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let port = listener.local_addr().unwrap().port();
    tokio::spawn(aros_server::http::listener::serve(listener, app, Default::default(), Some(state.link_runtime.clone()), std::future::pending()));
    let get = |path: &str, encoding: &str| {
        let (url, encoding) = (format!("http://127.0.0.1:{port}{path}"), encoding.to_string());
        async move {
            let r = reqwest::Client::new().get(url).header("Accept-Encoding", encoding).timeout(Duration::from_secs(20)).send().await.unwrap();
            let (code, h) = (r.status().as_u16(), r.headers().clone());
            (code, h, r.bytes().await.unwrap().len())
        }
    };
    let header = |h: &reqwest::header::HeaderMap, k: &str| h.get(k).and_then(|v| v.to_str().ok()).unwrap_or("").to_string();
    for enc in ["br", "gzip"] {
        let (code, h, n) = get("/assets/index-3f2a9c.js", enc).await;
        assert_eq!(code, 200);
        assert_eq!(header(&h, "content-encoding"), enc);
        assert!(n * 5 < js.len(), "{enc}: {n} bytes on the wire for {} (a repetitive file compresses well)", js.len());
        assert_eq!(header(&h, "cache-control"), "public, max-age=31536000, immutable");
    }
    let (_, h, n) = get("/assets/index-3f2a9c.js", "identity").await;
    assert_eq!((header(&h, "content-encoding"), n), (String::new(), js.len()), "no compression unless accepted");
    let (code, h, _) = get("/", "gzip").await;
    assert_eq!((code, header(&h, "cache-control")), (200, "no-cache".into()), "the page that names the assets is revalidated");
    let (code, h, _) = get("/assets/index-000000.js", "gzip").await;
    assert_eq!(code, 404);
    assert_eq!(header(&h, "cache-control"), "no-cache", "a missing asset is not cached for a year");
}
