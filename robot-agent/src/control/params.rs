//! Controller selection by name and parameter validation.
//!
//! [`ControllerParams`] is a serde enum tagged by `controller`, e.g.
//! `{"controller": "nmpc", "q": [1, 1, 1.3]}`; missing fields take the
//! paper's Table 1 defaults. [`ControllerParams::validate`] refuses anything
//! a controller could not run with and names the offending parameter.
//! `"variant": "paper"` starts from the paper-faithful preset
//! ([`ControllerParams::preset`], see [`crate::control::variant`]) instead
//! of our choices; other keys override it.

pub use crate::control::check::ParamError;
pub use crate::control::variant::Variant;
use crate::control::Limits;
use crate::control::{clf::ClfParams, mpsmc::MpsmcParams, nmpc::NmpcParams, pd::PdParams, smc::SmcParams, tbnmpc::TbnmpcParams};
use serde::{Deserialize, Serialize};
use std::fmt;
use std::str::FromStr;

/// The six controllers of the paper.
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ControllerKind {
    Pd,
    Clf,
    Smc,
    Nmpc,
    Tbnmpc,
    Mpsmc,
}

impl ControllerKind {
    pub const ALL: [ControllerKind; 6] = [Self::Pd, Self::Clf, Self::Smc, Self::Nmpc, Self::Tbnmpc, Self::Mpsmc];

    pub fn name(&self) -> &'static str {
        match self {
            Self::Pd => "pd",
            Self::Clf => "clf",
            Self::Smc => "smc",
            Self::Nmpc => "nmpc",
            Self::Tbnmpc => "tbnmpc",
            Self::Mpsmc => "mpsmc",
        }
    }
}

impl fmt::Display for ControllerKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for ControllerKind {
    type Err = ParamError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Self::ALL.into_iter().find(|k| k.name() == s.to_ascii_lowercase()).ok_or_else(|| ParamError::UnknownController(s.to_string()))
    }
}

/// Parameters of any controller, tagged by `controller`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "controller", rename_all = "lowercase")]
pub enum ControllerParams {
    Pd(PdParams),
    Clf(ClfParams),
    Smc(SmcParams),
    Nmpc(NmpcParams),
    Tbnmpc(TbnmpcParams),
    Mpsmc(MpsmcParams),
}

impl ControllerParams {
    /// Table 1 defaults for `kind`.
    pub fn default_for(kind: ControllerKind) -> Self {
        match kind {
            ControllerKind::Pd => Self::Pd(PdParams::default()),
            ControllerKind::Clf => Self::Clf(ClfParams::default()),
            ControllerKind::Smc => Self::Smc(SmcParams::default()),
            ControllerKind::Nmpc => Self::Nmpc(NmpcParams::default()),
            ControllerKind::Tbnmpc => Self::Tbnmpc(TbnmpcParams::default()),
            ControllerKind::Mpsmc => Self::Mpsmc(MpsmcParams::default()),
        }
    }

    /// Table 1 with a variant's choices: [`Variant::Paper`] turns off what
    /// the paper does not print (the PD's feed-forward).
    pub fn preset(kind: ControllerKind, variant: Variant) -> Self {
        let mut p = Self::default_for(kind);
        match &mut p {
            Self::Pd(x) => {
                x.variant = variant;
                x.feedforward = variant == Variant::Improved;
            }
            Self::Clf(x) => x.variant = variant,
            Self::Smc(x) => x.variant = variant,
            Self::Nmpc(x) => x.variant = variant,
            Self::Tbnmpc(x) => x.variant = variant,
            Self::Mpsmc(x) => x.variant = variant,
        }
        p
    }

    /// The command limits these parameters enforce.
    pub fn limits(&self) -> Limits {
        match self {
            Self::Pd(x) => x.limits,
            Self::Clf(x) => x.limits,
            Self::Smc(x) => x.limits,
            Self::Nmpc(x) => x.limits,
            Self::Tbnmpc(x) => x.limits,
            Self::Mpsmc(x) => x.limits,
        }
    }

    /// Which variant these parameters are.
    pub fn variant(&self) -> Variant {
        match self {
            Self::Pd(x) => x.variant,
            Self::Clf(x) => x.variant,
            Self::Smc(x) => x.variant,
            Self::Nmpc(x) => x.variant,
            Self::Tbnmpc(x) => x.variant,
            Self::Mpsmc(x) => x.variant,
        }
    }

    /// Parses parameters for a named controller from a JSON object of
    /// overrides (`{}` or null gives Table 1): the overrides go on top of
    /// the preset of their `variant` (default improved), key by key.
    pub fn from_json(kind: ControllerKind, overrides: &serde_json::Value) -> Result<Self, ParamError> {
        let obj = match overrides {
            serde_json::Value::Null => serde_json::Map::new(),
            serde_json::Value::Object(m) => m.clone(),
            other => return Err(ParamError::Invalid { name: "params".into(), message: format!("expected a JSON object, got {other}") }),
        };
        let variant = match obj.get("variant") {
            None => Variant::Improved,
            Some(serde_json::Value::String(v)) => {
                v.parse().map_err(|e: crate::names::UnknownName| ParamError::Invalid { name: "variant".into(), message: e.to_string() })?
            }
            Some(other) => return Err(ParamError::Invalid { name: "variant".into(), message: format!("expected \"paper\" or \"improved\", got {other}") }),
        };
        let mut base = serde_json::to_value(Self::preset(kind, variant)).map_err(|e| ParamError::Invalid { name: "params".into(), message: e.to_string() })?;
        merge(&mut base, serde_json::Value::Object(obj));
        // The tag is `kind`'s, whatever the overrides said; the object is
        // read as that controller's struct, not through the tagged enum,
        // whose buffering would lose the path that names the parameter
        // (`weights.q`).
        if let Some(o) = base.as_object_mut() {
            o.remove("controller");
        }
        fn typed<T: serde::de::DeserializeOwned>(v: serde_json::Value) -> Result<T, ParamError> {
            serde_path_to_error::deserialize(v).map_err(|e| {
                let name = e.path().to_string();
                ParamError::Invalid { name: if name == "." { "params".into() } else { name }, message: e.into_inner().to_string() }
            })
        }
        let p = match kind {
            ControllerKind::Pd => Self::Pd(typed(base)?),
            ControllerKind::Clf => Self::Clf(typed(base)?),
            ControllerKind::Smc => Self::Smc(typed(base)?),
            ControllerKind::Nmpc => Self::Nmpc(typed(base)?),
            ControllerKind::Tbnmpc => Self::Tbnmpc(typed(base)?),
            ControllerKind::Mpsmc => Self::Mpsmc(typed(base)?),
        };
        p.validate()?;
        Ok(p)
    }

    /// [`Self::from_json`] of typed overrides (`None` gives the preset).
    pub fn resolve(kind: ControllerKind, overrides: Option<&ParamOverrides>) -> Result<Self, ParamError> {
        match overrides {
            Some(o) => Self::from_json(kind, &serde_json::Value::Object(o.0.clone())),
            None => Self::from_json(kind, &serde_json::Value::Null),
        }
    }

    pub fn kind(&self) -> ControllerKind {
        match self {
            Self::Pd(_) => ControllerKind::Pd,
            Self::Clf(_) => ControllerKind::Clf,
            Self::Smc(_) => ControllerKind::Smc,
            Self::Nmpc(_) => ControllerKind::Nmpc,
            Self::Tbnmpc(_) => ControllerKind::Tbnmpc,
            Self::Mpsmc(_) => ControllerKind::Mpsmc,
        }
    }

    /// The controller's period and reference window (see [`super::Timing`]).
    pub fn timing(&self) -> super::Timing {
        let mpc = |dt: f64, horizon: usize| super::Timing { period_s: dt, window: horizon };
        match self {
            Self::Pd(_) | Self::Clf(_) | Self::Smc(_) => super::Timing { period_s: super::TABLE1_PERIOD_S, window: 10 },
            Self::Nmpc(p) => mpc(p.dt, p.horizon),
            Self::Tbnmpc(p) => mpc(p.dt, p.horizon),
            Self::Mpsmc(p) => mpc(p.dt, p.horizon),
        }
    }

    pub fn validate(&self) -> Result<(), ParamError> {
        match self {
            Self::Pd(p) => p.validate(),
            Self::Clf(p) => p.validate(),
            Self::Smc(p) => p.validate(),
            Self::Nmpc(p) => p.validate(),
            Self::Tbnmpc(p) => p.validate(),
            Self::Mpsmc(p) => p.validate(),
        }
    }
}

/// Overrides of a controller's parameters, as a request gives them: any
/// subset of that controller's parameter object (`PdParams`, …,
/// `MpsmcParams`), nested objects key by key, e.g. `{"variant": "paper",
/// "limits": {"v_max": 0.8}}`. Which controller they are for comes beside
/// them (`controller`), so they are kept as the object they came as and
/// typed by [`ControllerParams::resolve`], whose error names the field.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(transparent)]
pub struct ParamOverrides(pub serde_json::Map<String, serde_json::Value>);

/// The six parameter objects' schemas, with their controller and name:
/// the one list both schemas below are built from.
#[cfg(feature = "openapi")]
fn param_objects() -> [(ControllerKind, String, utoipa::openapi::RefOr<utoipa::openapi::schema::Schema>); 6] {
    use utoipa::ToSchema;
    fn of<T: ToSchema>(kind: ControllerKind) -> (ControllerKind, String, utoipa::openapi::RefOr<utoipa::openapi::schema::Schema>) {
        (kind, T::name().into_owned(), T::schema())
    }
    [
        of::<PdParams>(ControllerKind::Pd),
        of::<ClfParams>(ControllerKind::Clf),
        of::<SmcParams>(ControllerKind::Smc),
        of::<NmpcParams>(ControllerKind::Nmpc),
        of::<TbnmpcParams>(ControllerKind::Tbnmpc),
        of::<MpsmcParams>(ControllerKind::Mpsmc),
    ]
}

/// What the six parameter objects refer to (`Limits`, `Weights`, …).
#[cfg(feature = "openapi")]
fn param_object_references(schemas: &mut Vec<(String, utoipa::openapi::RefOr<utoipa::openapi::schema::Schema>)>) {
    use utoipa::ToSchema;
    PdParams::schemas(schemas);
    ClfParams::schemas(schemas);
    SmcParams::schemas(schemas);
    NmpcParams::schemas(schemas);
    TbnmpcParams::schemas(schemas);
    MpsmcParams::schemas(schemas);
}

/// The schema of [`ParamOverrides`]: any of the six parameter objects,
/// whose fields are all optional (their defaults are in the schema).
#[cfg(feature = "openapi")]
impl utoipa::PartialSchema for ParamOverrides {
    fn schema() -> utoipa::openapi::RefOr<utoipa::openapi::schema::Schema> {
        use utoipa::openapi::schema::{AnyOfBuilder, Ref};
        let any = AnyOfBuilder::new().description(Some(
            "Overrides of the controller's Table 1 parameters: any subset of its parameter object, nested objects key by key; `variant: \"paper\"` starts from the paper-faithful preset.",
        ));
        param_objects().into_iter().fold(any, |any, (_, name, _)| any.item(Ref::from_schema_name(name))).into()
    }
}

#[cfg(feature = "openapi")]
impl utoipa::ToSchema for ParamOverrides {
    fn schemas(schemas: &mut Vec<(String, utoipa::openapi::RefOr<utoipa::openapi::schema::Schema>)>) {
        schemas.extend(param_objects().into_iter().map(|(_, name, schema)| (name, schema)));
        param_object_references(schemas);
    }
}

/// The schema of [`ControllerParams`]: one of the six parameter objects
/// with its `controller` tag added. Written out rather than derived: the
/// derive composes `allOf [PdParams, {controller}]`, which no object
/// satisfies, since the parameter objects allow no other properties.
#[cfg(feature = "openapi")]
impl utoipa::PartialSchema for ControllerParams {
    fn schema() -> utoipa::openapi::RefOr<utoipa::openapi::schema::Schema> {
        use utoipa::openapi::schema::{Object, OneOfBuilder, Schema, Type};
        use utoipa::openapi::RefOr;
        fn tagged(kind: ControllerKind, schema: RefOr<Schema>) -> RefOr<Schema> {
            let RefOr::T(Schema::Object(mut o)) = schema else { return schema };
            let tag = Object::builder().schema_type(Type::String).enum_values(Some([kind.name()])).description(Some("Which controller."));
            o.properties.insert("controller".into(), tag.into());
            o.required.insert(0, "controller".into());
            RefOr::T(Schema::Object(o))
        }
        let one = OneOfBuilder::new().description(Some("Parameters of one controller, tagged by `controller`."));
        param_objects().into_iter().fold(one, |one, (kind, _, schema)| one.item(tagged(kind, schema))).into()
    }
}

#[cfg(feature = "openapi")]
impl utoipa::ToSchema for ControllerParams {
    fn schemas(schemas: &mut Vec<(String, utoipa::openapi::RefOr<utoipa::openapi::schema::Schema>)>) {
        // The six objects are inlined above; what they refer to is not.
        param_object_references(schemas);
    }
}

/// Puts `over` on top of `base`, object key by object key; anything else
/// (numbers, arrays, strings) replaces.
fn merge(base: &mut serde_json::Value, over: serde_json::Value) {
    match (base, over) {
        (serde_json::Value::Object(b), serde_json::Value::Object(o)) => {
            for (k, v) in o {
                match b.get_mut(&k) {
                    Some(slot) if slot.is_object() && v.is_object() => merge(slot, v),
                    _ => {
                        b.insert(k, v);
                    }
                }
            }
        }
        (b, o) => *b = o,
    }
}

#[cfg(test)]
mod variant_tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn the_paper_variant_is_the_printed_law_and_overrides_go_on_top() {
        let paper = ControllerParams::from_json(ControllerKind::Pd, &json!({"variant": "paper"})).unwrap();
        let ControllerParams::Pd(p) = &paper else { panic!() };
        assert!(!p.feedforward, "Eqs. 9–14 print no feed-forward");
        assert_eq!(paper.variant(), Variant::Paper);
        let tuned = ControllerParams::from_json(ControllerKind::Pd, &json!({"variant": "paper", "k_px": 1.2, "limits": {"v_max": 0.8}})).unwrap();
        let ControllerParams::Pd(t) = &tuned else { panic!() };
        assert_eq!((t.k_px, t.limits.v_max, t.limits.w_max, t.feedforward), (1.2, 0.8, 1.0, false), "a nested override keeps its siblings");
        let improved = ControllerParams::from_json(ControllerKind::Pd, &json!({})).unwrap();
        assert_eq!(improved.variant(), Variant::Improved);
        assert_eq!(improved, ControllerParams::default_for(ControllerKind::Pd));
        // The stored form says which ran, and reads back the same.
        let stored = serde_json::to_value(&paper).unwrap();
        assert_eq!(stored["variant"], "paper");
        assert_eq!(serde_json::from_value::<ControllerParams>(stored).unwrap(), paper);
    }

    #[test]
    fn a_variant_that_contradicts_its_parameters_or_is_unknown_is_refused_by_name() {
        let e = ControllerParams::from_json(ControllerKind::Pd, &json!({"variant": "paper", "feedforward": true})).unwrap_err();
        assert!(e.to_string().contains("`feedforward`"), "{e}");
        let e = ControllerParams::from_json(ControllerKind::Nmpc, &json!({"variant": "best"})).unwrap_err();
        assert!(e.to_string().contains("`variant`") && e.to_string().contains("paper or improved"), "{e}");
        for k in ControllerKind::ALL {
            let p = ControllerParams::from_json(k, &json!({"variant": "paper"})).unwrap();
            assert_eq!(p.variant(), Variant::Paper, "{k}");
            p.validate().unwrap();
        }
    }
}
