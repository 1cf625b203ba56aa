//! Paths: generated for an orchard by the simulator's generator, or
//! uploaded as JSON or CSV, and validated: finite numbers, strictly
//! increasing time, within the command limits, at most 500 000 samples.
//!
//! * `POST /api/v1/paths` with JSON `{"orchard_id", "name"?, "spec"?}` generates
//!   (spec: `aros_agent::orchard::PathSpec`, defaults to the paper's trial).
//! * JSON `{"name", "orchard_id"?, "samples": [{t, x, y, theta, v, omega, segment?}]}` uploads.
//! * `Content-Type: text/csv` with header `t,x,y,theta,v,omega[,segment]`
//!   uploads; `?name=` and `?orchard_id=` in the query.

use crate::api::extract::{Operator, Viewer};
use crate::api::orchards;
use crate::error::{ApiError, ApiJson, ApiResult};
use crate::state::AppState;
use crate::store::db::now;
use aros_agent::link::MAX_SERVER_MESSAGE;
use aros_agent::orchard::{Path as TrialPath, PathSpec, Segment};
use aros_agent::reference::ReferenceSample;
use axum::body::Bytes;
use axum::extract::{Path, Query, State};
use axum::http::{HeaderMap, StatusCode};
use serde::Deserialize;
use serde_json::json;
use std::collections::HashMap;

pub const MAX_SAMPLES: usize = 500_000;

/// The recording rate's period: paths are stored uniformly at 25 Hz.
pub const PATH_DT: f64 = 0.04;

/// Longest path [s]: `MAX_SAMPLES` at 25 Hz, the same cap after resampling
/// as before it, so an upload's work and storage are bounded by its span
/// and not only by the samples it sends.
pub const MAX_DURATION_S: f64 = (MAX_SAMPLES - 1) as f64 * PATH_DT;

/// One uploaded sample: time [s], pose [m, m, rad], reference inputs [m/s, rad/s].
#[derive(Debug, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub(crate) struct UploadSample {
    t: f64,
    x: f64,
    y: f64,
    theta: f64,
    v: f64,
    omega: f64,
    /// `straight`, `small_t_turn` or `large_t_turn`.
    #[serde(default)]
    #[schema(value_type = Option<String>)]
    segment: Option<Segment>,
}

/// `POST /api/v1/paths` as JSON: `orchard_id` (and optionally `spec`)
/// generates the paper's trial path; `samples` uploads one.
#[derive(Debug, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub(crate) struct CreatePath {
    #[serde(default)]
    orchard_id: Option<i64>,
    #[serde(default)]
    name: Option<String>,
    /// The generator's settings (`aros_agent::orchard::PathSpec`).
    #[serde(default)]
    #[schema(value_type = Option<Object>)]
    spec: Option<PathSpec>,
    #[serde(default)]
    samples: Option<Vec<UploadSample>>,
}

/// A stored path.
#[derive(Debug, serde::Serialize, utoipa::ToSchema)]
pub struct PathSummary {
    pub id: i64,
    pub name: String,
    pub orchard_id: Option<i64>,
    /// `generated` or `uploaded`.
    pub source: String,
    /// [s]
    pub duration_s: f64,
    /// [m]
    pub length_m: f64,
    /// 25 Hz samples; not in the list.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub samples: Option<usize>,
}

/// A path with its points.
#[derive(Debug, serde::Serialize, utoipa::ToSchema)]
pub struct PathDetail {
    #[serde(flatten)]
    pub summary: PathSummary,
    /// At 5 Hz, or 25 Hz with `?full=true`.
    pub points: Vec<PathPoint>,
}

/// One point of a path: time [s], pose [m, m, rad], reference inputs [m/s, rad/s].
#[derive(Debug, serde::Serialize, utoipa::ToSchema)]
pub struct PathPoint {
    pub t: f64,
    pub x: f64,
    pub y: f64,
    pub theta: f64,
    pub v: f64,
    pub omega: f64,
    /// `straight`, `small_t_turn` or `large_t_turn`.
    pub segment: String,
}

/// Validates uploaded samples and builds the path.
fn validate(samples: Vec<UploadSample>) -> Result<TrialPath, ApiError> {
    if samples.len() < 2 || samples.len() > MAX_SAMPLES {
        return Err(ApiError::Invalid(format!("`samples`: between 2 and {MAX_SAMPLES} samples required, got {}", samples.len())));
    }
    let mut prev_t = f64::NEG_INFINITY;
    let mut out = Vec::with_capacity(samples.len());
    let mut segs = Vec::with_capacity(samples.len());
    for (i, s) in samples.into_iter().enumerate() {
        for (name, v) in [("t", s.t), ("x", s.x), ("y", s.y), ("theta", s.theta), ("v", s.v), ("omega", s.omega)] {
            if !v.is_finite() {
                return Err(ApiError::Invalid(format!("`samples[{i}].{name}` must be a finite number")));
            }
        }
        if s.t <= prev_t {
            return Err(ApiError::Invalid(format!("`samples[{i}].t` = {} does not increase (previous {prev_t})", s.t)));
        }
        if s.v.abs() > 1.0 + 1e-9 || s.omega.abs() > 1.0 + 1e-9 {
            return Err(ApiError::Invalid(format!("`samples[{i}]`: v = {} m/s, ω = {} rad/s exceed the limits |v| ≤ 1, |ω| ≤ 1", s.v, s.omega)));
        }
        if s.x.abs() > 1e5 || s.y.abs() > 1e5 {
            return Err(ApiError::Invalid(format!("`samples[{i}]`: position more than 100 km from the map origin")));
        }
        prev_t = s.t;
        out.push(ReferenceSample { t: s.t, x: s.x, y: s.y, theta: s.theta, v: s.v, omega: s.omega });
        segs.push(s.segment.unwrap_or(Segment::Straight));
    }
    let t0 = out[0].t;
    let span = out[out.len() - 1].t - t0;
    if span.is_nan() || span > MAX_DURATION_S {
        return Err(ApiError::Invalid(format!(
            "`samples[{}].t`: the path spans {span:.6e} s, over the {MAX_DURATION_S} s ({MAX_SAMPLES} samples at 25 Hz) a path may last",
            out.len() - 1
        )));
    }
    out.iter_mut().for_each(|s| s.t -= t0);
    // The path samples must be uniform for index lookup: resample if not.
    Ok(resample(TrialPath { samples: out, segments: segs }))
}

/// Linear resampling at 25 Hz (the recording rate), keeping labels. The
/// caller bounds the span by [`MAX_DURATION_S`], so the output has at most
/// [`MAX_SAMPLES`] samples.
fn resample(p: TrialPath) -> TrialPath {
    let dt = PATH_DT;
    let uniform = p.samples.windows(2).all(|w| ((w[1].t - w[0].t) - dt).abs() < 1e-9);
    if uniform {
        return p;
    }
    let total = p.samples.last().map(|s| s.t).unwrap_or(0.0);
    let n = ((total / dt).floor() as usize).min(MAX_SAMPLES - 1);
    let mut j = 0;
    let mut samples = Vec::with_capacity(n + 1);
    let mut segments = Vec::with_capacity(n + 1);
    for k in 0..=n {
        let t = k as f64 * dt;
        while j + 1 < p.samples.len() && p.samples[j + 1].t <= t {
            j += 1;
        }
        let (a, b) = (p.samples[j], p.samples[(j + 1).min(p.samples.len() - 1)]);
        let f = if b.t > a.t { ((t - a.t) / (b.t - a.t)).clamp(0.0, 1.0) } else { 0.0 };
        samples.push(ReferenceSample {
            t,
            x: a.x + f * (b.x - a.x),
            y: a.y + f * (b.y - a.y),
            theta: a.theta + f * (b.theta - a.theta),
            v: a.v + f * (b.v - a.v),
            omega: a.omega + f * (b.omega - a.omega),
        });
        segments.push(p.segments[j]);
    }
    TrialPath { samples, segments }
}

fn parse_csv(text: &str) -> Result<Vec<UploadSample>, ApiError> {
    let mut lines = text.lines().filter(|l| !l.trim().is_empty());
    let header: Vec<String> = lines.next().ok_or_else(|| ApiError::Invalid("CSV is empty".into()))?.split(',').map(|h| h.trim().to_ascii_lowercase()).collect();
    let col = |name: &str| header.iter().position(|h| h == name);
    let idx: Vec<usize> = ["t", "x", "y", "theta", "v", "omega"]
        .iter()
        .map(|n| col(n).ok_or_else(|| ApiError::Invalid(format!("CSV header lacks column `{n}` (need t,x,y,theta,v,omega[,segment])"))))
        .collect::<Result<_, _>>()?;
    let seg = col("segment");
    let mut out = Vec::new();
    for (i, line) in lines.enumerate() {
        if out.len() >= MAX_SAMPLES {
            return Err(ApiError::Invalid(format!("CSV has more than {MAX_SAMPLES} rows")));
        }
        let f: Vec<&str> = line.split(',').map(str::trim).collect();
        let num = |k: usize| -> Result<f64, ApiError> {
            f.get(idx[k])
                .and_then(|s| s.parse::<f64>().ok())
                .ok_or_else(|| ApiError::Invalid(format!("CSV row {}: column `{}` is not a number", i + 2, header[idx[k]])))
        };
        let segment = match seg.and_then(|c| f.get(c)) {
            None | Some(&"") => None,
            Some(s) => Some(
                serde_json::from_value(json!(s))
                    .map_err(|_| ApiError::Invalid(format!("CSV row {}: segment `{s}` is not straight, small_t_turn or large_t_turn", i + 2)))?,
            ),
        };
        out.push(UploadSample { t: num(0)?, x: num(1)?, y: num(2)?, theta: num(3)?, v: num(4)?, omega: num(5)?, segment });
    }
    Ok(out)
}

fn summary(id: i64, name: &str, orchard_id: Option<i64>, source: &str, p: &TrialPath) -> PathSummary {
    PathSummary {
        id,
        name: name.to_string(),
        orchard_id,
        source: source.to_string(),
        duration_s: p.duration(),
        length_m: p.length(),
        samples: Some(p.samples.len()),
    }
}

#[utoipa::path(post, path = "/api/v1/paths", tag = "paths", params(("name" = Option<String>, Query, description = "Name, for CSV uploads"), ("orchard_id" = Option<i64>, Query, description = "Orchard, for CSV uploads")), request_body(content((CreatePath = "application/json"), (String = "text/csv")), description = "JSON `{orchard_id, name?, spec?}` generates; JSON `{name, samples: [{t,x,y,theta,v,omega,segment?}]}` or `text/csv` with header `t,x,y,theta,v,omega[,segment]` uploads"), responses((status = 201, description = "Path summary", body = PathSummary), (status = 404, description = "No such orchard", body = crate::error::ErrorBody), (status = 422, description = "Invalid samples, naming the field", body = crate::error::ErrorBody)))]
pub async fn create(
    _: Operator,
    State(st): State<AppState>,
    headers: HeaderMap,
    Query(q): Query<HashMap<String, String>>,
    body: Bytes,
) -> ApiResult<(StatusCode, ApiJson<PathSummary>)> {
    let blocking = |f: Box<dyn FnOnce() -> ApiResult<TrialPath> + Send>| async move {
        tokio::task::spawn_blocking(f).await.map_err(|e| ApiError::Unavailable(format!("path task failed: {e}")))?
    };
    let (name, orchard_id, source, path) = match crate::error::body_kind(&headers) {
        Some(crate::error::BodyKind::Csv) => {
            let oid = q.get("orchard_id").map(|s| s.parse::<i64>().map_err(|_| ApiError::Invalid("`orchard_id` must be an integer".into()))).transpose()?;
            let path = blocking(Box::new(move || {
                let text = std::str::from_utf8(&body).map_err(|_| ApiError::BadRequest("CSV body is not UTF-8".into()))?;
                validate(parse_csv(text)?)
            }))
            .await?;
            (q.get("name").cloned().unwrap_or_else(|| "uploaded path".into()), oid, "uploaded", path)
        }
        Some(crate::error::BodyKind::Json) => {
            let req: CreatePath = crate::error::parse_object(&body)?;
            if let Some(oid) = req.orchard_id {
                orchards::load(&st, oid).await?;
            }
            match (req.samples, req.orchard_id) {
                (Some(s), oid) => (req.name.unwrap_or_else(|| "uploaded path".into()), oid, "uploaded", blocking(Box::new(move || validate(s))).await?),
                (None, Some(oid)) => {
                    let orchard = orchards::load(&st, oid).await?;
                    let spec = req.spec.unwrap_or_default();
                    spec.validate().map_err(|e| ApiError::Invalid(e.to_string().replacen('`', "`spec.", 1)))?;
                    let p = blocking(Box::new(move || Ok(TrialPath::orchard(&orchard, &spec)))).await?;
                    (req.name.unwrap_or_else(|| "generated trial path".into()), Some(oid), "generated", p)
                }
                (None, None) => return Err(ApiError::Invalid("give `orchard_id` to generate a path, or `samples` to upload one".into())),
            }
        }
        None => return Err(ApiError::BadRequest("expected Content-Type application/json or text/csv".into())),
    };
    let (path, text) = tokio::task::spawn_blocking(move || {
        let text = serde_json::to_string(&path);
        (path, text)
    })
    .await
    .map_err(|e| ApiError::Unavailable(format!("path task failed: {e}")))?;
    let text = text.map_err(|e| ApiError::Invalid(e.to_string()))?;
    fits_the_link(text.len(), if source == "generated" { "spec.target_duration" } else { "samples" }, path.duration())?;
    let id = store(&st, orchard_id, &name, source, text, &path).await?;
    Ok((StatusCode::CREATED, ApiJson(summary(id, &name, orchard_id, source, &path))))
}

/// Stores a path (`text`, its JSON) and returns its id.
pub(crate) async fn store(st: &AppState, orchard_id: Option<i64>, name: &str, source: &str, text: String, path: &TrialPath) -> ApiResult<i64> {
    Ok(sqlx::query_scalar::<_, i64>(
        "INSERT INTO paths (orchard_id, name, source, samples, duration_s, length_m, created_at) VALUES ($1, $2, $3, $4, $5, $6, $7) RETURNING id",
    )
    .bind(orchard_id)
    .bind(name)
    .bind(source)
    .bind(text)
    .bind(path.duration())
    .bind(path.length())
    .bind(now())
    .fetch_one(&st.pool)
    .await?)
}

/// A trial sends its path to the agent in one `start_trial` message, which
/// must fit the link's frame limit ([`MAX_SERVER_MESSAGE`]); a path that
/// does not is refused when it is created, naming `field`, rather than
/// queueing a trial that can never start.
pub(crate) fn fits_the_link(json_bytes: usize, field: &str, duration_s: f64) -> ApiResult<()> {
    if json_bytes + START_TRIAL_HEADROOM <= MAX_SERVER_MESSAGE {
        return Ok(());
    }
    let per_second = json_bytes as f64 / duration_s.max(PATH_DT);
    let longest = ((MAX_SERVER_MESSAGE - START_TRIAL_HEADROOM) as f64 / per_second).floor();
    Err(ApiError::Invalid(format!(
        "`{field}`: this {duration_s:.0} s path is {:.1} MiB as a start_trial message, over the agent link's {} MiB frame limit; paths up to about {longest} s fit",
        json_bytes as f64 / 1048576.0,
        MAX_SERVER_MESSAGE >> 20
    )))
}

/// Room in a `start_trial` message for everything but the path.
const START_TRIAL_HEADROOM: usize = 64 << 10;

pub(crate) async fn load(st: &AppState, id: i64) -> ApiResult<(String, Option<i64>, String, TrialPath)> {
    let row: Option<(String, Option<i64>, String, String)> =
        sqlx::query_as("SELECT name, orchard_id, source, samples FROM paths WHERE id = $1").bind(id).fetch_optional(&st.pool).await?;
    let (name, oid, source, text) = row.ok_or_else(|| ApiError::NotFound(format!("no path {id}")))?;
    let p = serde_json::from_str(&text).map_err(|e| ApiError::Unavailable(format!("path {id} is corrupt: {e}")))?;
    Ok((name, oid, source, p))
}

/// A stored path's first pose, read without building the rest of it (the
/// readiness checks ask for it at every status).
pub(crate) async fn first_pose(st: &AppState, id: i64) -> ApiResult<aros_agent::geometry::Pose> {
    let row: Option<(String,)> = sqlx::query_as("SELECT samples FROM paths WHERE id = $1").bind(id).fetch_optional(&st.pool).await?;
    let (text,) = row.ok_or_else(|| ApiError::NotFound(format!("`path_id`: no path {id}")))?;
    let head: Head = serde_json::from_str(&text).map_err(|e| ApiError::Unavailable(format!("path {id} is corrupt: {e}")))?;
    head.samples.0.map(|s| s.pose()).ok_or_else(|| ApiError::Unavailable(format!("path {id} has no samples")))
}

/// A path's JSON with only its first sample built.
#[derive(serde::Deserialize)]
struct Head {
    samples: First,
}

struct First(Option<aros_agent::reference::ReferenceSample>);

impl<'de> serde::Deserialize<'de> for First {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct Visit;
        impl<'de> serde::de::Visitor<'de> for Visit {
            type Value = First;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("a list of samples")
            }
            fn visit_seq<A: serde::de::SeqAccess<'de>>(self, mut seq: A) -> Result<First, A::Error> {
                let first = seq.next_element()?;
                while seq.next_element::<serde::de::IgnoredAny>()?.is_some() {}
                Ok(First(first))
            }
        }
        d.deserialize_seq(Visit)
    }
}

#[utoipa::path(get, path = "/api/v1/paths/{id}", tag = "paths", params(("id" = i64, Path, description = "Path id"), ("full" = Option<bool>, Query, description = "All 25 Hz points instead of 5 Hz")), responses((status = 200, description = "Path with points and segment labels", body = PathDetail), (status = 404, description = "No such path", body = crate::error::ErrorBody)))]
pub async fn get_one(_: Viewer, State(st): State<AppState>, Path(id): Path<i64>, Query(q): Query<HashMap<String, String>>) -> ApiResult<ApiJson<PathDetail>> {
    let (name, oid, source, p) = load(&st, id).await?;
    let summary = summary(id, &name, oid, &source, &p);
    // Samples are returned decimated to 5 Hz unless ?full=true.
    let stride = if q.get("full").is_some_and(|f| f == "true") { 1 } else { 5 };
    let points = p
        .samples
        .iter()
        .zip(&p.segments)
        .step_by(stride)
        .map(|(s, g)| PathPoint { t: s.t, x: s.x, y: s.y, theta: s.theta, v: s.v, omega: s.omega, segment: aros_agent::record::name_of(g) })
        .collect();
    Ok(ApiJson(PathDetail { summary, points }))
}

#[utoipa::path(get, path = "/api/v1/paths", tag = "paths", responses((status = 200, description = "Paths", body = Vec<PathSummary>)))]
pub async fn list(_: Viewer, State(st): State<AppState>) -> ApiResult<ApiJson<Vec<PathSummary>>> {
    let rows: Vec<(i64, String, Option<i64>, String, f64, f64)> =
        sqlx::query_as("SELECT id, name, orchard_id, source, duration_s, length_m FROM paths ORDER BY id").fetch_all(&st.pool).await?;
    Ok(ApiJson(
        rows.into_iter()
            .map(|(id, name, orchard_id, source, duration_s, length_m)| PathSummary { id, name, orchard_id, source, duration_s, length_m, samples: None })
            .collect(),
    ))
}

#[cfg(test)]
mod fuzz {
    //! Bounded fuzz of the path upload: any samples and any CSV text give a
    //! path within the caps or an error naming a field, never a panic.
    use super::*;
    use proptest::prelude::*;

    fn value() -> impl Strategy<Value = f64> {
        prop_oneof![-2.0..2.0f64, (-300i32..300).prop_map(|e| 10f64.powi(e)), Just(f64::NAN), Just(f64::INFINITY), Just(-0.0), (0.0..25_000.0f64),]
    }

    fn sample() -> impl Strategy<Value = UploadSample> {
        (value(), value(), value(), value(), value(), value()).prop_map(|(t, x, y, theta, v, omega)| UploadSample { t, x, y, theta, v, omega, segment: None })
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

        #[test]
        fn any_samples_give_a_bounded_path_or_a_named_error(mut samples in prop::collection::vec(sample(), 0..40), sort in any::<bool>()) {
            if sort {
                samples.sort_by(|a, b| a.t.total_cmp(&b.t));
            }
            match validate(samples) {
                Ok(p) => {
                    prop_assert!(p.samples.len() <= MAX_SAMPLES);
                    prop_assert_eq!(p.samples.len(), p.segments.len());
                    prop_assert!(p.samples.windows(2).all(|w| ((w[1].t - w[0].t) - PATH_DT).abs() < 1e-6));
                }
                Err(e) => prop_assert!(crate::error::field_of(&e.to_string()).is_some(), "{e}"),
            }
        }

        #[test]
        fn any_csv_text_is_parsed_or_refused(text in "(t,x,y,theta,v,omega(,segment)?\n)?([-0-9.e,a-z ]{0,60}\n){0,20}") {
            if let Ok(rows) = parse_csv(&text) {
                let _ = validate(rows);
            }
        }
    }
}
