//! Plugin registries, one per trait, filled at link time with [`inventory`].
//!
//! A plugin is data: a name, a one-line summary and a builder from typed TOML parameters,
//! submitted next to its implementation with the `register_*!` macro of its trait. A user's
//! crate registers the same way as ours; all it needs is a dependency on `hire-core`.
//!
//! ```
//! use hire_core::config::PartConfig;
//! use hire_core::registry::ArbiterPlugin;
//! use hire_core::{Authority, AuthorityArbiter, WrenchSample};
//!
//! struct Never;
//! impl AuthorityArbiter for Never {
//!     fn update(&mut self, _: &WrenchSample) -> Authority { Authority::Reasoner }
//!     fn authority(&self) -> Authority { Authority::Reasoner }
//!     fn request_release(&mut self) {}
//!     fn reset(&mut self) {}
//! }
//! hire_core::register_arbiter!("doc-never", "never grants the executor authority", |_cfg| Ok(Box::new(Never)));
//!
//! let part = PartConfig::parse("type = \"doc-never\"").unwrap();
//! let arbiter = ArbiterPlugin::build(&part).unwrap();
//! assert_eq!(arbiter.authority(), Authority::Reasoner);
//! let err = ArbiterPlugin::build(&PartConfig::parse("type = \"doc-nevr\"").unwrap()).err().unwrap();
//! assert!(err.to_string().contains("doc-never"));
//! ```

use crate::{
    AuthorityArbiter, ContactEntry, HistoryEncoder, HybridController, InteractionManifold, Limits,
    Resampler, Result,
};

/// One row of a registry listing.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PluginInfo {
    /// The name used in `type = "..."`.
    pub name: &'static str,
    /// One line saying what it is.
    pub summary: &'static str,
}

/// A registry, as the `plugins` listing sees it.
pub struct RegistryInfo {
    /// The trait the registry is for (e.g. `Resampler`).
    pub trait_name: &'static str,
    /// Position in listings (smaller first).
    pub order: u32,
    /// Its plugins, sorted by name; an error if two share a name.
    pub list: fn() -> Result<Vec<PluginInfo>>,
}
inventory::collect!(RegistryInfo);

/// Every registry with its plugins, in listing order (what `hire-bench plugins` prints).
pub fn all_registries() -> Vec<(&'static str, Result<Vec<PluginInfo>>)> {
    let mut regs: Vec<&RegistryInfo> = inventory::iter::<RegistryInfo>.into_iter().collect();
    regs.sort_by_key(|r| (r.order, r.trait_name));
    regs.into_iter()
        .map(|r| (r.trait_name, (r.list)()))
        .collect()
}

/// The registry listing as text, grouped by trait.
pub fn listing() -> String {
    let mut out = String::new();
    for (name, list) in all_registries() {
        match list {
            Ok(list) => {
                out.push_str(&format!("{name} ({})\n", list.len()));
                for p in list {
                    out.push_str(&format!("  {:<22} {}\n", p.name, p.summary));
                }
            }
            Err(e) => out.push_str(&format!("{name}: ERROR {e}\n")),
        }
    }
    out
}

/// Declare a plugin registry for one trait. Used in `hire-core` for the five traits and by
/// other crates for their own extension points (a model backbone, a training method).
///
/// `$entry` becomes a struct with `name`, `summary` and `build`, plus lookups that detect
/// duplicate names and list the registered ones when a name is unknown.
#[macro_export]
macro_rules! declare_registry {
    (
        $(#[$meta:meta])*
        $vis:vis struct $entry:ident for $trait_name:literal, order $order:literal,
        macro $macro_kind:literal, build fn($($arg:ident : $argty:ty),*) -> $out:ty;
    ) => {
        $(#[$meta])*
        $vis struct $entry {
            /// The name used in `type = "..."`.
            pub name: &'static str,
            /// One line saying what it is.
            pub summary: &'static str,
            /// Builds the plugin from its part config.
            pub build: fn(&$crate::config::PartConfig $(, $argty)*) -> $crate::Result<$out>,
        }
        $crate::__private::inventory::collect!($entry);

        impl $entry {
            /// A registry entry (used by the `register_*!` macros).
            pub const fn new(
                name: &'static str,
                summary: &'static str,
                build: fn(&$crate::config::PartConfig $(, $argty)*) -> $crate::Result<$out>,
            ) -> Self {
                Self { name, summary, build }
            }

            fn map() -> &'static $crate::Result<
                ::std::collections::BTreeMap<&'static str, &'static $entry>,
                (&'static str, &'static str),
            > {
                static MAP: ::std::sync::OnceLock<
                    $crate::Result<
                        ::std::collections::BTreeMap<&'static str, &'static $entry>,
                        (&'static str, &'static str),
                    >,
                > = ::std::sync::OnceLock::new();
                MAP.get_or_init(|| {
                    let mut m = ::std::collections::BTreeMap::new();
                    for e in $crate::__private::inventory::iter::<$entry> {
                        if m.insert(e.name, e).is_some() {
                            return Err(($trait_name, e.name));
                        }
                    }
                    Ok(m)
                })
            }

            fn checked_map() -> $crate::Result<
                &'static ::std::collections::BTreeMap<&'static str, &'static $entry>,
            > {
                Self::map().as_ref().map_err(|(kind, name)| $crate::Error::DuplicatePlugin {
                    kind,
                    name: name.to_string(),
                })
            }

            /// The registered plugins, sorted by name.
            pub fn list() -> $crate::Result<::std::vec::Vec<$crate::registry::PluginInfo>> {
                Ok(Self::checked_map()?
                    .values()
                    .map(|e| $crate::registry::PluginInfo { name: e.name, summary: e.summary })
                    .collect())
            }

            /// The registered names, sorted.
            pub fn names() -> ::std::vec::Vec<&'static str> {
                Self::checked_map().map(|m| m.keys().copied().collect()).unwrap_or_default()
            }

            /// The entry registered as `part.type_name`; an unknown name lists the known ones.
            pub fn find(part: &$crate::config::PartConfig) -> $crate::Result<&'static $entry> {
                let m = Self::checked_map()?;
                m.get(part.type_name.as_str()).copied().ok_or_else(|| {
                    $crate::Error::UnknownPlugin(::std::boxed::Box::new($crate::error::UnknownPlugin {
                        file: part.site.file.clone(),
                        key: if part.site.key.is_empty() {
                            "type".to_string()
                        } else {
                            format!("{}.type", part.site.key)
                        },
                        kind: $trait_name,
                        macro_kind: $macro_kind,
                        name: part.type_name.clone(),
                        known: m.keys().map(|k| format!("`{k}`")).collect::<Vec<_>>().join(", "),
                    }))
                })
            }

            /// Find the plugin named by `part` and build it.
            pub fn build(part: &$crate::config::PartConfig $(, $arg: $argty)*) -> $crate::Result<$out> {
                (Self::find(part)?.build)(part $(, $arg)*)
            }
        }

        $crate::__private::inventory::submit! {
            $crate::registry::RegistryInfo {
                trait_name: $trait_name,
                order: $order,
                list: $entry::list,
            }
        }
    };
}

/// The wrench normalization of a dataset: what a history encoder divides forces and moments by
/// (computed from the training demonstrations and stored with every checkpoint).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WrenchScales {
    /// Force scale (N).
    pub force_n: f64,
    /// Moment scale (N·m).
    pub moment_nm: f64,
}

impl Default for WrenchScales {
    /// 10 N and 1 N·m: the order of the simulated tasks' contact wrenches.
    fn default() -> Self {
        WrenchScales {
            force_n: 10.0,
            moment_nm: 1.0,
        }
    }
}

/// What a history encoder is built with: where its parameters live, the width to project to
/// and the dataset's wrench scales. An encoder's own `force_scale` / `moment_scale` parameters,
/// where it has them, override `scales`.
pub struct EncoderCtx<'a> {
    /// Parameter store (named `vb.pp(...)` paths become checkpoint keys).
    pub vb: candle_nn::VarBuilder<'a>,
    /// Width of the tokens the backbone expects (`W_O` output size).
    pub out_dim: usize,
    /// The training data's wrench normalization.
    pub scales: WrenchScales,
}

declare_registry! {
    /// A registered [`Resampler`].
    pub struct ResamplerPlugin for "Resampler", order 0, macro "resampler",
        build fn() -> Box<dyn Resampler>;
}
declare_registry! {
    /// A registered [`HistoryEncoder`].
    pub struct HistoryEncoderPlugin for "HistoryEncoder", order 1, macro "history_encoder",
        build fn(ctx: &EncoderCtx<'_>) -> Box<dyn HistoryEncoder>;
}
declare_registry! {
    /// A registered [`InteractionManifold`], instantiated from a contact entry.
    pub struct ManifoldPlugin for "InteractionManifold", order 2, macro "manifold",
        build fn(entry: &ContactEntry) -> Box<dyn InteractionManifold>;
}
declare_registry! {
    /// A registered [`HybridController`], built against the limits it must respect.
    pub struct ControllerPlugin for "HybridController", order 3, macro "controller",
        build fn(limits: &Limits) -> Box<dyn HybridController>;
}
declare_registry! {
    /// A registered [`AuthorityArbiter`].
    pub struct ArbiterPlugin for "AuthorityArbiter", order 4, macro "arbiter",
        build fn() -> Box<dyn AuthorityArbiter>;
}

/// Register a [`Resampler`]: `register_resampler!("name", "summary", |part| Ok(Box::new(..)))`.
#[macro_export]
macro_rules! register_resampler {
    ($name:expr, $summary:expr, $build:expr $(,)?) => {
        $crate::__private::inventory::submit! {
            $crate::registry::ResamplerPlugin::new($name, $summary, $build)
        }
    };
}

/// Register a [`HistoryEncoder`]: the builder gets the part and an [`EncoderCtx`].
#[macro_export]
macro_rules! register_history_encoder {
    ($name:expr, $summary:expr, $build:expr $(,)?) => {
        $crate::__private::inventory::submit! {
            $crate::registry::HistoryEncoderPlugin::new($name, $summary, $build)
        }
    };
}

/// Register an [`InteractionManifold`]: the builder gets the part and the [`ContactEntry`].
#[macro_export]
macro_rules! register_manifold {
    ($name:expr, $summary:expr, $build:expr $(,)?) => {
        $crate::__private::inventory::submit! {
            $crate::registry::ManifoldPlugin::new($name, $summary, $build)
        }
    };
}

/// Register a [`HybridController`]: the builder gets the part and the [`Limits`].
#[macro_export]
macro_rules! register_controller {
    ($name:expr, $summary:expr, $build:expr $(,)?) => {
        $crate::__private::inventory::submit! {
            $crate::registry::ControllerPlugin::new($name, $summary, $build)
        }
    };
}

/// Register an [`AuthorityArbiter`]: the builder gets the part.
#[macro_export]
macro_rules! register_arbiter {
    ($name:expr, $summary:expr, $build:expr $(,)?) => {
        $crate::__private::inventory::submit! {
            $crate::registry::ArbiterPlugin::new($name, $summary, $build)
        }
    };
}
