//! Orchards: created from a tree-row spec (map frame, metres) or from
//! GeoJSON rows in WGS84; read back as GeoJSON.
//!
//! GeoJSON input is a FeatureCollection of LineString rows (two or more
//! [lon, lat] positions, `properties.spacing` in metres, default 1). The
//! orchard model has rows along the map's x axis (east), so rows must run
//! east–west within 5°; anything else is refused with a message.
//!
//! Every orchard has its own map frame: the UTM grid shifted to its
//! `origin` (x east, y north). A GeoJSON orchard's origin is its first row's
//! first position; a row spec may give `origin: {lat, lon}` (without one it
//! is placed at the Simcoe station, the frame such specs were given in
//! before origins existed). Simulations of its paths drive in that frame,
//! and their simulated GNSS fixes lie in the orchard.

use crate::api::extract::{Operator, Viewer};
use crate::api::geojson::{
    FeatureCollectionType, FeatureType, Geometry, OrchardCollection, OrchardFeature, OrchardFeatureProperties, OrchardProperties, RowCollection, RowExtent,
};
use crate::error::{ApiError, ApiJson, ApiResult};
use crate::state::AppState;
use crate::store::db::now;
use aros_agent::orchard::{GeoPoint, Orchard, TreeRow};
use aros_agent::sensors::gnss::LocalFrame;
use axum::extract::{Path, State};
use axum::http::StatusCode;
use serde::{Deserialize, Serialize};

/// `POST /api/v1/orchards`: a name and exactly one of `rows` or `geojson`.
#[derive(Debug, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct CreateOrchard {
    /// 1 to 200 characters.
    pub name: String,
    /// Tree rows in the map frame [m].
    #[serde(default)]
    pub rows: Option<Vec<TreeRow>>,
    /// Rows as GeoJSON LineStrings in WGS84.
    #[serde(default)]
    pub geojson: Option<RowCollection>,
    /// The map frame's origin, for `rows`.
    #[serde(default)]
    pub origin: Option<GeoPoint>,
}

fn validate_origin(o: &GeoPoint) -> Result<(), ApiError> {
    if !(o.lat.is_finite() && (-80.0..=84.0).contains(&o.lat)) {
        return Err(ApiError::Invalid(format!("`origin.lat`: must be within the UTM domain, −80° to 84°, got {}", o.lat)));
    }
    if !(o.lon.is_finite() && (-180.0..=180.0).contains(&o.lon)) {
        return Err(ApiError::Invalid(format!("`origin.lon`: must be between −180° and 180°, got {}", o.lon)));
    }
    Ok(())
}

/// A row's positions as (lat, lon), or the named reason they are not a row.
fn row_positions(g: &RowCollection, i: usize) -> Result<Vec<(f64, f64)>, ApiError> {
    let Geometry::LineString { coordinates } = &g.features[i].geometry else {
        return Err(ApiError::Invalid(format!("`geojson.features[{i}].geometry`: rows must be LineString geometries")));
    };
    let pts: Option<Vec<(f64, f64)>> = coordinates.iter().map(|c| (c.len() == 2 || c.len() == 3).then(|| (c[1], c[0]))).collect();
    pts.filter(|p| p.len() >= 2).ok_or_else(|| ApiError::Invalid(format!("`geojson.features[{i}].geometry`: need at least two [lon, lat] positions")))
}

/// The first position of a GeoJSON orchard's first row: its map origin.
fn geojson_origin(g: &RowCollection) -> Result<GeoPoint, ApiError> {
    if g.features.is_empty() {
        return Err(ApiError::Invalid("`geojson.features`: at least one row required".into()));
    }
    let (lat, lon) = row_positions(g, 0)?[0];
    let o = GeoPoint { lat, lon };
    validate_origin(&o).map_err(|_| ApiError::Invalid(format!("`geojson.features[0]`: position ({lon}, {lat}) is not WGS84 lon/lat within the UTM domain")))?;
    Ok(o)
}

fn validate_rows(rows: &[TreeRow]) -> Result<(), ApiError> {
    if rows.is_empty() || rows.len() > 200 {
        return Err(ApiError::Invalid(format!("`rows`: 1 to 200 rows required, got {}", rows.len())));
    }
    for (i, r) in rows.iter().enumerate() {
        if ![r.y, r.x_start, r.x_end, r.spacing].iter().all(|v| v.is_finite()) {
            return Err(ApiError::Invalid(format!("`rows[{i}]`: every number must be finite")));
        }
        if r.spacing < 0.2 || r.spacing > 50.0 {
            return Err(ApiError::Invalid(format!("`rows[{i}].spacing`: must be between 0.2 and 50 m, got {}", r.spacing)));
        }
        if r.x_end <= r.x_start || r.x_end - r.x_start > 2000.0 {
            return Err(ApiError::Invalid(format!("`rows[{i}]`: x_end must exceed x_start by at most 2000 m")));
        }
    }
    Ok(())
}

fn rows_from_geojson(g: &RowCollection, frame: &LocalFrame) -> Result<Vec<TreeRow>, ApiError> {
    let mut rows = Vec::new();
    for (i, f) in g.features.iter().enumerate() {
        let pts = row_positions(g, i)?;
        for &(lat, lon) in &pts {
            if !(-90.0..=90.0).contains(&lat) || !(-180.0..=180.0).contains(&lon) {
                return Err(ApiError::Invalid(format!("`geojson.features[{i}]`: position ({lon}, {lat}) is not WGS84 lon/lat")));
            }
        }
        let (a, b) = (frame.to_map(pts[0].0, pts[0].1), frame.to_map(pts[pts.len() - 1].0, pts[pts.len() - 1].1));
        let angle = (b.1 - a.1).atan2(b.0 - a.0).to_degrees();
        let off = (angle.rem_euclid(180.0)).min(180.0 - angle.rem_euclid(180.0));
        if off > 5.0 {
            return Err(ApiError::Invalid(format!("`geojson.features[{i}]`: rows must run east–west within 5°, this one is {off:.1}° off")));
        }
        let spacing = f.properties.as_ref().and_then(|p| p.spacing).unwrap_or(1.0);
        rows.push(TreeRow { y: 0.5 * (a.1 + b.1), x_start: a.0.min(b.0), x_end: a.0.max(b.0), spacing });
    }
    Ok(rows)
}

/// The orchard as GeoJSON (WGS84): row LineStrings, then tree Points. A
/// position the frame cannot express (outside the UTM domain, which the
/// origin checks rule out) leaves its feature out rather than writing an
/// invalid one.
pub fn to_geojson(id: i64, o: &Orchard) -> OrchardCollection {
    let frame = o.frame();
    let ll = |x: f64, y: f64| frame.to_wgs84(x, y).ok().map(|(lat, lon)| vec![lon, lat]);
    let feature = |geometry, properties| OrchardFeature { kind: FeatureType::Feature, geometry, properties };
    let rows = o.rows.iter().enumerate().filter_map(|(i, r)| {
        let coordinates = vec![ll(r.x_start, r.y)?, ll(r.x_end, r.y)?];
        let map = RowExtent { y: r.y, x_start: r.x_start, x_end: r.x_end };
        Some(feature(Geometry::LineString { coordinates }, OrchardFeatureProperties::Row { row: i, spacing: r.spacing, map }))
    });
    let trees =
        o.trees().into_iter().filter_map(|(x, y)| Some(feature(Geometry::Point { coordinates: ll(x, y)? }, OrchardFeatureProperties::Tree { map: [x, y] })));
    OrchardCollection {
        kind: FeatureCollectionType::FeatureCollection,
        id,
        name: o.name.clone(),
        features: rows.chain(trees).collect(),
        properties: OrchardProperties {
            id,
            name: o.name.clone(),
            frame: "map (ENU on the UTM grid, x east, y north, from origin)".into(),
            origin: o.origin(),
            lanes_y: o.lanes(),
            rows: o.rows.clone(),
        },
    }
}

/// An orchard in the list.
#[derive(Debug, Serialize, utoipa::ToSchema)]
pub struct OrchardSummary {
    pub id: i64,
    pub name: String,
    /// How many tree rows.
    pub rows: usize,
    /// UNIX seconds.
    pub created_at: f64,
}

#[utoipa::path(post, path = "/api/v1/orchards", tag = "orchards", request_body = CreateOrchard, responses((status = 201, description = "The orchard as GeoJSON", body = OrchardCollection), (status = 422, description = "Invalid rows, naming the field", body = crate::error::ErrorBody)))]
pub async fn create(_: Operator, State(st): State<AppState>, ApiJson(body): ApiJson<CreateOrchard>) -> ApiResult<(StatusCode, ApiJson<OrchardCollection>)> {
    let name = body.name.trim().to_string();
    if name.is_empty() || name.len() > 200 {
        return Err(ApiError::Invalid("`name`: 1 to 200 characters".into()));
    }
    let (rows, origin) = match (body.rows, body.geojson, body.origin) {
        (Some(r), None, origin) => {
            if let Some(o) = &origin {
                validate_origin(o)?;
            }
            (r, origin)
        }
        (None, Some(g), None) => {
            let origin = geojson_origin(&g)?;
            (rows_from_geojson(&g, &LocalFrame::new(origin.lat, origin.lon))?, Some(origin))
        }
        (None, Some(_), Some(_)) => {
            return Err(ApiError::Invalid("`origin`: a GeoJSON orchard's origin is its first position; give `origin` only with `rows`".into()))
        }
        _ => return Err(ApiError::Invalid("give exactly one of `rows` (tree-row spec) or `geojson`".into())),
    };
    validate_rows(&rows)?;
    let o = Orchard { name, rows, origin };
    let spec = serde_json::to_string(&o).map_err(|e| ApiError::Invalid(e.to_string()))?;
    let id = sqlx::query_scalar::<_, i64>("INSERT INTO orchards (name, spec, created_at) VALUES ($1, $2, $3) RETURNING id")
        .bind(&o.name)
        .bind(spec)
        .bind(now())
        .fetch_one(&st.pool)
        .await?;
    Ok((StatusCode::CREATED, ApiJson(to_geojson(id, &o))))
}

pub(crate) async fn load(st: &AppState, id: i64) -> ApiResult<Orchard> {
    let row: Option<(String,)> = sqlx::query_as("SELECT spec FROM orchards WHERE id = $1").bind(id).fetch_optional(&st.pool).await?;
    let (spec,) = row.ok_or_else(|| ApiError::NotFound(format!("no orchard {id}")))?;
    serde_json::from_str(&spec).map_err(|e| ApiError::Unavailable(format!("orchard {id} is corrupt: {e}")))
}

#[utoipa::path(get, path = "/api/v1/orchards/{id}", tag = "orchards", params(("id" = i64, Path, description = "Orchard id")), responses((status = 200, description = "The orchard as GeoJSON (trees and rows, WGS84)", body = OrchardCollection), (status = 404, description = "No such orchard", body = crate::error::ErrorBody)))]
pub async fn get_one(_: Viewer, State(st): State<AppState>, Path(id): Path<i64>) -> ApiResult<ApiJson<OrchardCollection>> {
    Ok(ApiJson(to_geojson(id, &load(&st, id).await?)))
}

#[utoipa::path(get, path = "/api/v1/orchards", tag = "orchards", responses((status = 200, description = "Orchards, oldest first", body = Vec<OrchardSummary>)))]
pub async fn list(_: Viewer, State(st): State<AppState>) -> ApiResult<ApiJson<Vec<OrchardSummary>>> {
    let rows: Vec<(i64, String, String, f64)> = sqlx::query_as("SELECT id, name, spec, created_at FROM orchards ORDER BY id").fetch_all(&st.pool).await?;
    Ok(ApiJson(
        rows.into_iter()
            .map(|(id, name, spec, created_at)| {
                let rows = serde_json::from_str::<Orchard>(&spec).map_or(0, |o| o.rows.len());
                OrchardSummary { id, name, rows, created_at }
            })
            .collect(),
    ))
}
