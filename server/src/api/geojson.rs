//! The GeoJSON (RFC 7946) that orchards are read and written in, as typed
//! bodies: a FeatureCollection of row LineStrings coming in, of row
//! LineStrings and tree Points going out. Positions are `[lon, lat]` in
//! WGS84 degrees (RFC 7946 §3.1.1; an altitude may follow and is ignored).
//! Foreign members and unknown `properties` keys, which GIS tools add, are
//! accepted and ignored on input.

use aros_agent::orchard::{GeoPoint, TreeRow};
use serde::{Deserialize, Serialize};

/// `"FeatureCollection"`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, utoipa::ToSchema)]
pub enum FeatureCollectionType {
    FeatureCollection,
}

/// `"Feature"`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, utoipa::ToSchema)]
pub enum FeatureType {
    Feature,
}

/// The geometries an orchard uses.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(tag = "type")]
pub enum Geometry {
    /// A tree: one position `[lon, lat]`.
    Point { coordinates: Vec<f64> },
    /// A row: two or more positions `[lon, lat]`.
    LineString { coordinates: Vec<Vec<f64>> },
}

/// A row's properties on input; other keys are ignored.
#[derive(Debug, Clone, Default, PartialEq, Deserialize, utoipa::ToSchema)]
pub struct RowInProperties {
    /// Tree spacing along the row [m]; default 1.
    #[serde(default)]
    pub spacing: Option<f64>,
}

/// One row of an uploaded orchard.
#[derive(Debug, Clone, PartialEq, Deserialize, utoipa::ToSchema)]
pub struct RowFeature {
    #[serde(rename = "type")]
    pub kind: FeatureType,
    /// A LineString running east–west within 5°.
    pub geometry: Geometry,
    #[serde(default)]
    pub properties: Option<RowInProperties>,
}

/// An orchard as uploaded: its rows.
#[derive(Debug, Clone, PartialEq, Deserialize, utoipa::ToSchema)]
pub struct RowCollection {
    #[serde(rename = "type")]
    pub kind: FeatureCollectionType,
    pub features: Vec<RowFeature>,
}

/// A row's extent in the orchard's map frame [m].
#[derive(Debug, Clone, PartialEq, Serialize, utoipa::ToSchema)]
pub struct RowExtent {
    pub y: f64,
    pub x_start: f64,
    pub x_end: f64,
}

/// What a feature of an orchard is, with its map-frame geometry.
#[derive(Debug, Clone, PartialEq, Serialize, utoipa::ToSchema)]
#[serde(tag = "kind", rename_all = "lowercase")]
pub enum OrchardFeatureProperties {
    /// A tree row, numbered from 0 in the orchard's order.
    Row {
        row: usize,
        /// Tree spacing [m].
        spacing: f64,
        map: RowExtent,
    },
    /// A tree; `map` is its map-frame position `[x, y]` [m].
    Tree { map: [f64; 2] },
}

/// A row or a tree of an orchard.
#[derive(Debug, Clone, PartialEq, Serialize, utoipa::ToSchema)]
pub struct OrchardFeature {
    #[serde(rename = "type")]
    pub kind: FeatureType,
    pub geometry: Geometry,
    pub properties: OrchardFeatureProperties,
}

/// The orchard as a whole: its map frame and rows.
#[derive(Debug, Clone, PartialEq, Serialize, utoipa::ToSchema)]
pub struct OrchardProperties {
    pub id: i64,
    pub name: String,
    /// The map frame, in words.
    pub frame: String,
    /// The map frame's geodetic origin.
    pub origin: GeoPoint,
    /// Lane centre lines y [m]: between neighbouring rows and one row
    /// spacing outside the first and last.
    pub lanes_y: Vec<f64>,
    /// The rows in the map frame [m].
    pub rows: Vec<TreeRow>,
}

/// An orchard as GeoJSON: row LineStrings and tree Points in WGS84, with
/// the orchard's own description in `properties` (`id` and `name` also as
/// foreign members, as earlier versions gave them).
#[derive(Debug, Clone, PartialEq, Serialize, utoipa::ToSchema)]
pub struct OrchardCollection {
    #[serde(rename = "type")]
    pub kind: FeatureCollectionType,
    pub id: i64,
    pub name: String,
    pub features: Vec<OrchardFeature>,
    pub properties: OrchardProperties,
}
