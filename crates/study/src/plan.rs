//! A study plan (`studies/*.toml`): the configs to compare, the seeds, the store and the splits
//! to score.
//!
//! ```toml
//! store = "../runs/demo/store"   # relative to the plan file, or absolute
//! splits = ["val", "test"]       # default: test
//! seeds = [1, 2, 3]
//! reference = "cmflow"           # paired differences against this config
//!
//! [[config]]
//! name = "cmflow"
//! method = "cmflow"              # cmflow | cmflow-t | raflow | icp | graph-prior | ego-oracle | doppler
//! size = "small"                 # paper | small (default small)
//! supervision = "o,l,c"          # none | o | o,l | o,c | o,l,c | d | d,l | d,l,c | gt | jgwtf | pointpwc
//!                                # (default: o,l,c; none for raflow)
//! ego = "network"                # network | doppler: whose ego motion a model's flow uses at test time
//! doppler_rotation = "yaw-rate"  # yaw-rate | none: the Doppler ego motion's rotation (method doppler,
//!                                # ego doppler and supervision d)
//! epochs = 16                    # the most epochs
//! patience = 4                   # optional: stop when val RNE has not improved for 4 epochs
//! train_fraction = 1.0           # optional
//! compat = "fixed"               # optional
//! seeds = [1, 2, 3, 4, 5]        # optional: overrides the plan's seeds
//!
//! [[config]]
//! name = "cmflow+doppler-ego"
//! rescore = "cmflow"             # no training of its own: the runs of config "cmflow" (listed
//! ego = "doppler"                # earlier), scored with another ego; takes its seeds
//! ```

use std::path::{Path, PathBuf};

use cmflow_eval::{DopplerEgoConfig, DopplerRotation};
use cmflow_nn::loss::{DopplerCueConfig, Supervision};
use cmflow_nn::scoring::Method;
use cmflow_nn::train::TrainConfig;
use cmflow_nn::{ModelKind, SizePreset};
use cmflow_supervision::Compat;
use cmflow_vod::Split;
use serde::{Deserialize, Serialize};

use crate::StudyError;

/// The plan as written.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlanFile {
    pub store: PathBuf,
    #[serde(default)]
    pub splits: Vec<String>,
    pub seeds: Vec<u64>,
    pub reference: Option<String>,
    #[serde(rename = "config")]
    pub configs: Vec<ConfigSpec>,
}

/// One config of a plan as written.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ConfigSpec {
    pub name: String,
    pub method: String,
    pub size: Option<String>,
    pub supervision: Option<String>,
    pub epochs: Option<usize>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub patience: Option<usize>,
    pub batch_size: Option<usize>,
    pub lr: Option<f64>,
    pub train_fraction: Option<f64>,
    pub compat: Option<String>,
    pub seeds: Option<Vec<u64>>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ego: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub doppler_rotation: Option<String>,
    /// Re-score the trained runs of this (earlier) config instead of training.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rescore: Option<String>,
}

/// What a config runs.
#[derive(Clone, Debug)]
pub enum Recipe {
    /// A network trained per seed (the config's `seed` is replaced by each run's).
    Train(Box<TrainConfig>),
    /// A non-learned method: one run, the same for every seed.
    Baseline(Method),
}

impl Recipe {
    /// The training config of a learned recipe.
    pub fn train_config(&self) -> Option<&TrainConfig> {
        match self {
            Recipe::Train(cfg) => Some(cfg),
            Recipe::Baseline(_) => None,
        }
    }
}

/// A resolved config.
#[derive(Clone, Debug)]
pub struct StudyConfig {
    pub name: String,
    pub recipe: Recipe,
    /// Learned configs: the radar's Doppler ego motion in place of the network's at test time.
    pub doppler_ego: Option<DopplerEgoConfig>,
    /// Learned configs: the config whose run folders this one scores (itself, unless
    /// `rescore` names another).
    pub trains_as: String,
    /// The seeds it runs with (one, `0`, for a baseline).
    pub seeds: Vec<u64>,
}

/// A resolved plan.
#[derive(Clone, Debug)]
pub struct Plan {
    /// The text it was read from (kept beside the results, so a rerun can tell it is the same
    /// study).
    pub file: PlanFile,
    pub store: PathBuf,
    pub splits: Vec<Split>,
    pub configs: Vec<StudyConfig>,
    pub reference: Option<String>,
}

impl Plan {
    /// Reads and checks a plan file; a relative store is taken from the plan's folder.
    pub fn read(path: &Path) -> Result<Self, StudyError> {
        let text = std::fs::read_to_string(path).map_err(|e| StudyError::Plan {
            path: path.to_owned(),
            message: e.to_string(),
        })?;
        let file: PlanFile = toml::from_str(&text).map_err(|e| StudyError::Plan {
            path: path.to_owned(),
            message: e.to_string(),
        })?;
        let base = path.parent().unwrap_or(Path::new("."));
        Self::resolve(file, base).map_err(|message| StudyError::Plan {
            path: path.to_owned(),
            message,
        })
    }

    /// Checks `file` and resolves its configs; a relative store is joined to `base`.
    pub fn resolve(file: PlanFile, base: &Path) -> Result<Self, String> {
        if file.configs.is_empty() {
            return Err("no [[config]]".into());
        }
        let mut names: Vec<&str> = file.configs.iter().map(|c| c.name.as_str()).collect();
        names.sort_unstable();
        if let Some(w) = names.windows(2).find(|w| w[0] == w[1]) {
            return Err(format!("config name {:?} appears twice", w[0]));
        }
        if let Some(r) = &file.reference
            && !names.contains(&r.as_str())
        {
            return Err(format!("reference {r:?} is not a config of the plan"));
        }
        let splits = if file.splits.is_empty() {
            vec![Split::Test]
        } else {
            file.splits
                .iter()
                .map(|s| s.parse::<Split>())
                .collect::<Result<_, _>>()?
        };
        let mut configs: Vec<StudyConfig> = Vec::with_capacity(file.configs.len());
        for c in &file.configs {
            let resolved = resolve_config(c, &file.seeds, &configs).map_err(|e| format!("config {:?}: {e}", c.name))?;
            configs.push(resolved);
        }
        Ok(Self {
            store: if file.store.is_absolute() {
                file.store.clone()
            } else {
                base.join(&file.store)
            },
            splits,
            configs,
            reference: file.reference.clone(),
            file,
        })
    }

    /// Every (config, seed) run in plan order.
    pub fn runs(&self) -> Vec<(&StudyConfig, u64)> {
        self.configs
            .iter()
            .flat_map(|c| c.seeds.iter().map(move |&s| (c, s)))
            .collect()
    }
}

fn doppler_rotation(c: &ConfigSpec) -> Result<DopplerRotation, String> {
    match c.doppler_rotation.as_deref() {
        None | Some("yaw-rate") => Ok(DopplerRotation::YawRate),
        Some("none") => Ok(DopplerRotation::None),
        Some("registration") => Ok(DopplerRotation::Registration),
        Some(other) => Err(format!(
            "doppler_rotation {other:?}: expected yaw-rate, registration or none"
        )),
    }
}

/// `ego` of a learned config: `None` for the network's own.
fn doppler_ego(c: &ConfigSpec) -> Result<Option<DopplerEgoConfig>, String> {
    match c.ego.as_deref() {
        None | Some("network") => Ok(None),
        Some("doppler") => Ok(Some(DopplerEgoConfig {
            rotation: doppler_rotation(c)?,
            ..DopplerEgoConfig::default()
        })),
        Some(other) => Err(format!("ego {other:?}: expected network or doppler")),
    }
}

/// A `rescore` config: the earlier learned config's recipe and seeds, its own ego.
fn resolve_rescore(c: &ConfigSpec, parent: &str, earlier: &[StudyConfig]) -> Result<StudyConfig, String> {
    let trained = earlier
        .iter()
        .find(|e| e.name == parent)
        .ok_or_else(|| format!("rescore {parent:?}: no such config earlier in the plan"))?;
    if trained.recipe.train_config().is_none() {
        return Err(format!("rescore {parent:?}: that config trains nothing"));
    }
    let own_training = c.size.is_some()
        || c.supervision.is_some()
        || c.epochs.is_some()
        || c.patience.is_some()
        || c.batch_size.is_some()
        || c.lr.is_some()
        || c.train_fraction.is_some()
        || c.compat.is_some()
        || c.seeds.is_some();
    let same_method = c.method.parse::<ModelKind>().ok() == trained.recipe.train_config().map(|cfg| cfg.model);
    if own_training || !same_method {
        return Err(format!(
            "rescore {parent:?}: a re-scored config takes its method, training and seeds from {parent:?}; give only name, method (the same), rescore, ego and doppler_rotation"
        ));
    }
    Ok(StudyConfig {
        name: c.name.clone(),
        recipe: trained.recipe.clone(),
        doppler_ego: doppler_ego(c)?,
        trains_as: trained.trains_as.clone(),
        seeds: trained.seeds.clone(),
    })
}

fn resolve_config(c: &ConfigSpec, plan_seeds: &[u64], earlier: &[StudyConfig]) -> Result<StudyConfig, String> {
    if let Some(parent) = &c.rescore {
        return resolve_rescore(c, parent, earlier);
    }
    let seeds = c.seeds.clone().unwrap_or_else(|| plan_seeds.to_vec());
    let recipe = match c.method.as_str() {
        "icp" => Recipe::Baseline(Method::Icp(cmflow_eval::IcpConfig::default())),
        "ego-oracle" => Recipe::Baseline(Method::EgoOracle),
        "graph-prior" => Recipe::Baseline(Method::GraphPrior(cmflow_eval::GraphPriorConfig::default())),
        "doppler" => Recipe::Baseline(Method::Doppler(DopplerEgoConfig {
            rotation: doppler_rotation(c)?,
            ..DopplerEgoConfig::default()
        })),
        model => {
            let model: ModelKind = model.parse()?;
            let supervision: Supervision = match &c.supervision {
                Some(s) => s.parse()?,
                None if model == ModelKind::Raflow => Supervision::NONE,
                None => Supervision::ALL,
            };
            let defaults = TrainConfig::default();
            Recipe::Train(Box::new(TrainConfig {
                model,
                supervision,
                size: c.size.as_deref().map_or(Ok(SizePreset::Small), str::parse)?,
                epochs: c.epochs.unwrap_or(16),
                patience: c.patience,
                batch_size: c.batch_size.unwrap_or(defaults.batch_size),
                lr: c.lr.unwrap_or(defaults.lr),
                train_fraction: c.train_fraction,
                compat: c.compat.as_deref().map_or(Ok(Compat::Fixed), str::parse)?,
                doppler: DopplerCueConfig {
                    rotation: doppler_rotation(c)?,
                    yaw: None,
                },
                ..defaults
            }))
        }
    };
    let (seeds, doppler_ego) = match recipe {
        Recipe::Baseline(_) if c.ego.is_some() => return Err("ego applies to learned methods only".into()),
        Recipe::Baseline(_) => (vec![0], None),
        Recipe::Train(_) if seeds.is_empty() => return Err("no seeds".into()),
        Recipe::Train(_) => (seeds, doppler_ego(c)?),
    };
    Ok(StudyConfig {
        name: c.name.clone(),
        recipe,
        seeds,
        doppler_ego,
        trains_as: c.name.clone(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<Plan, String> {
        Plan::resolve(toml::from_str(text).map_err(|e| e.to_string())?, Path::new("/plans"))
    }

    #[test]
    fn the_shipped_plans_parse() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../studies");
        for name in [
            "smoke.toml",
            "paper.toml",
            "paper-fig6.toml",
            "baselines.toml",
            "paper-v2.toml",
        ] {
            let plan = Plan::read(&dir.join(name)).unwrap_or_else(|e| panic!("{name}: {e}"));
            assert!(!plan.runs().is_empty(), "{name}");
        }
        let paper = Plan::read(&dir.join("paper.toml")).unwrap();
        // Table 2's rows have five seeds, baselines one run.
        let seeds = |n: &str| paper.configs.iter().find(|c| c.name == n).unwrap().seeds.len();
        assert_eq!((seeds("cmflow-o"), seeds("raflow"), seeds("icp")), (5, 3, 1));
    }

    /// `paper-fig6.toml` re-runs part of `paper.toml`: its results only stand for the paper
    /// plan's if every config is written the same (seeds aside) and the data is the same.
    #[test]
    fn the_fig6_plan_repeats_the_paper_plans_configs() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../studies");
        let paper = Plan::read(&dir.join("paper.toml")).unwrap().file;
        let fig6 = Plan::read(&dir.join("paper-fig6.toml")).unwrap().file;
        assert_eq!(
            (&fig6.store, &fig6.splits, &fig6.seeds),
            (&paper.store, &paper.splits, &paper.seeds)
        );
        let without_seeds = |c: &ConfigSpec| ConfigSpec {
            seeds: None,
            ..c.clone()
        };
        for config in &fig6.configs {
            let same = paper.configs.iter().find(|c| c.name == config.name);
            assert_eq!(same.map(without_seeds), Some(without_seeds(config)), "{}", config.name);
        }
    }

    #[test]
    fn configs_resolve_with_defaults_and_errors_name_the_config() {
        let plan = parse(
            r#"
store = "store"
seeds = [3, 4]
[[config]]
name = "a"
method = "cmflow-t"
train_fraction = 0.5
[[config]]
name = "r"
method = "raflow"
"#,
        )
        .unwrap();
        assert_eq!(plan.store, Path::new("/plans/store"));
        assert_eq!(plan.splits, [Split::Test]);
        let Recipe::Train(a) = &plan.configs[0].recipe else {
            panic!()
        };
        assert_eq!(
            (a.model, a.supervision, a.size),
            (ModelKind::CmflowT, Supervision::ALL, SizePreset::Small)
        );
        assert_eq!(a.train_fraction, Some(0.5));
        let Recipe::Train(r) = &plan.configs[1].recipe else {
            panic!()
        };
        assert_eq!(r.supervision, Supervision::NONE);
        assert_eq!(plan.runs().len(), 4);
        for (bad, needle) in [
            (
                "store = \"s\"\nseeds = [1]\n[[config]]\nname = \"x\"\nmethod = \"pointnet\"\n",
                "x",
            ),
            (
                "store = \"s\"\nseeds = [1]\nreference = \"y\"\n[[config]]\nname = \"x\"\nmethod = \"icp\"\n",
                "reference",
            ),
            (
                "store = \"s\"\nseeds = [1]\n[[config]]\nname = \"x\"\nmethod = \"icp\"\n[[config]]\nname = \"x\"\nmethod = \"icp\"\n",
                "twice",
            ),
            (
                "store = \"s\"\nseeds = []\n[[config]]\nname = \"x\"\nmethod = \"cmflow\"\n",
                "no seeds",
            ),
        ] {
            let err = parse(bad).unwrap_err();
            assert!(err.contains(needle), "{needle}: {err}");
        }
    }
}
