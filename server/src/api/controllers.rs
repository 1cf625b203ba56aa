//! Controllers: the six controllers with their Table 1 default parameters,
//! and a dry-run validation of a parameter set. The dashboard builds its
//! trial form from the defaults and checks every edit here before it sends
//! anything, so the rules live in one place: `aros_agent::control`.

use crate::api::extract::Viewer;
use crate::error::{ApiError, ApiJson, ApiResult};
use aros_agent::control::{ControllerKind, ControllerParams, ParamError, ParamOverrides};
use axum::extract::Path;

/// The paper section of each controller, for the dashboard's labels.
fn section(kind: ControllerKind) -> &'static str {
    match kind {
        ControllerKind::Pd => "PD (Sec. 4.1, Eqs. 9, 12–14)",
        ControllerKind::Clf => "CLF (Sec. 4.2, Eqs. 15–18)",
        ControllerKind::Smc => "SMC (Sec. 4.3, Eqs. 20–31)",
        ControllerKind::Nmpc => "NMPC (Sec. 4.5)",
        ControllerKind::Tbnmpc => "Tube-based NMPC (Sec. 4.6)",
        ControllerKind::Mpsmc => "Model-predictive sliding mode (Sec. 4.7)",
    }
}

/// The parameters that Table 1 of the paper lists; the rest are solver and
/// implementation settings.
fn table1_keys(kind: ControllerKind) -> &'static [&'static str] {
    match kind {
        ControllerKind::Pd => &["k_px", "k_py", "k_ptheta", "k_dx", "k_dtheta"],
        ControllerKind::Clf => &["k_x", "k_y", "k_theta"],
        ControllerKind::Smc => &["lambda_y", "lambda_theta", "q", "p"],
        ControllerKind::Nmpc => &["weights"],
        ControllerKind::Tbnmpc => &["nominal", "ancillary"],
        ControllerKind::Mpsmc => &["nominal", "f_aux", "r_aux", "lambda_y", "lambda_theta"],
    }
}

/// A controller the API offers, with its Table 1 defaults.
#[derive(Debug, serde::Serialize, utoipa::ToSchema)]
pub struct ControllerInfo {
    /// `pd`, `clf`, `smc`, `nmpc`, `tbnmpc` or `mpsmc`.
    pub name: &'static str,
    /// The paper's section.
    pub title: &'static str,
    /// The parameters Table 1 gives (the others are ours, documented).
    pub table1: Vec<&'static str>,
    /// Every parameter at its default, tagged by `controller`.
    pub defaults: ControllerParams,
}

fn describe(kind: ControllerKind) -> ControllerInfo {
    ControllerInfo { name: kind.name(), title: section(kind), table1: table1_keys(kind).to_vec(), defaults: ControllerParams::default_for(kind) }
}

#[utoipa::path(get, path = "/api/v1/controllers", tag = "controllers", responses((status = 200, description = "The six controllers with their Table 1 defaults", body = Vec<ControllerInfo>)))]
pub async fn list(_: Viewer) -> ApiJson<Vec<ControllerInfo>> {
    ApiJson(ControllerKind::ALL.iter().map(|k| describe(*k)).collect())
}

/// A parameter set that validated.
#[derive(Debug, serde::Serialize, utoipa::ToSchema)]
pub struct Validated {
    /// Always true (an invalid set is a 422 naming the parameter).
    pub valid: bool,
    /// The resolved parameters: the overrides on the defaults.
    pub params: ControllerParams,
}

/// Validates a parameter set (overrides on the defaults) without starting
/// anything; the 422 message names the parameter, e.g. `weights.q`.
#[utoipa::path(post, path = "/api/v1/controllers/{name}/validate", tag = "controllers", params(("name" = String, Path, description = "pd, clf, smc, nmpc, tbnmpc or mpsmc")), request_body(content = ParamOverrides, description = "Parameter overrides: any subset of the controller's parameter object"), responses((status = 200, description = "Valid: the resolved parameters", body = Validated), (status = 422, description = "The invalid parameter, named", body = crate::error::ErrorBody)))]
pub async fn validate(_: Viewer, Path(name): Path<String>, ApiJson(params): ApiJson<ParamOverrides>) -> ApiResult<ApiJson<Validated>> {
    let kind: ControllerKind = name.parse().map_err(|e: ParamError| ApiError::Invalid(format!("`controller`: {e}")))?;
    let p = ControllerParams::resolve(kind, Some(&params)).map_err(|e| ApiError::Invalid(format!("`params`: {e}")))?;
    Ok(ApiJson(Validated { valid: true, params: p }))
}
