//! A study plan (`studies/*.toml`): the configs to compare, the seeds, the store and the splits
//! to score.
//!
//! A learned config's training options are a partial [`TrainConfig`]: any of its keys, with the
//! names and values `cmflow train --config` takes (`supervision` also as the CLI's text, e.g.
//! `"o,l,c"`). A plan's `[train]` table sets them for every learned config, a config's own keys
//! override that, and whatever neither sets is [`TrainConfig`]'s default for the method (so a
//! plan and `cmflow train` cannot disagree on a default). `model` comes from `method` and `seed`
//! from `seeds`.
//!
//! ```toml
//! store = "../runs/demo/store"   # relative to the plan file, or absolute
//! splits = ["val", "test"]       # default: test
//! seeds = [1, 2, 3]
//! reference = "cmflow"           # paired differences against this config
//!
//! [train]                        # every learned config starts from these
//! size = "small"                 # paper | small (TrainConfig's default: paper)
//! epochs = 16                    # the most epochs (default 60)
//! patience = 4                   # stop when val RNE has not improved for 4 epochs
//!
//! [[config]]
//! name = "cmflow"
//! method = "cmflow"              # cmflow | cmflow-t | raflow | icp | graph-prior | ego-oracle | doppler
//! supervision = "o,l,c"          # none | o | o,l | o,c | o,l,c | d | d,l | d,l,c | gt | jgwtf | pointpwc
//!                                # (default: o,l,c; none for raflow)
//! ego = "network"                # network | doppler: whose ego motion a model's flow uses at test time
//! doppler_rotation = "yaw-rate"  # yaw-rate | registration | none: the Doppler ego motion's rotation
//!                                # (method doppler, ego doppler and supervision d)
//! train_fraction = 1.0           # any other TrainConfig key: batch_size, lr, compat, points, ...
//! seeds = [1, 2, 3, 4, 5]        # optional: overrides the plan's seeds
//!
//! [[config]]
//! name = "cmflow+doppler-ego"
//! rescore = "cmflow"             # no training of its own: the runs of config "cmflow" (listed
//! ego = "doppler"                # earlier), scored with another ego; takes its seeds
//! ```

use std::path::{Path, PathBuf};

use cmflow_eval::{DopplerEgoConfig, DopplerRotation};
use cmflow_nn::ModelKind;
use cmflow_nn::loss::Supervision;
use cmflow_nn::scoring::Method;
use cmflow_nn::train::TrainConfig;
use cmflow_vod::Split;
use serde::{Deserialize, Serialize};
use serde_json::Value;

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
    /// Training options of every learned config (a partial [`TrainConfig`]).
    #[serde(default, skip_serializing_if = "toml::Table::is_empty")]
    pub train: toml::Table,
    #[serde(rename = "config")]
    pub configs: Vec<ConfigSpec>,
}

/// One config of a plan as written.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ConfigSpec {
    pub name: String,
    pub method: String,
    pub seeds: Option<Vec<u64>>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ego: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub doppler_rotation: Option<String>,
    /// Re-score the trained runs of this (earlier) config instead of training.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rescore: Option<String>,
    /// Its own training options (a partial [`TrainConfig`]), over the plan's `[train]`.
    #[serde(flatten)]
    pub train: toml::Table,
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
        check_train_keys(&file.train).map_err(|e| format!("[train]: {e}"))?;
        let mut configs: Vec<StudyConfig> = Vec::with_capacity(file.configs.len());
        for c in &file.configs {
            let resolved = resolve_config(c, &file, &configs).map_err(|e| format!("config {:?}: {e}", c.name))?;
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
    let same_method = c.method.parse::<ModelKind>().ok() == trained.recipe.train_config().map(|cfg| cfg.model);
    if !c.train.is_empty() || c.seeds.is_some() || !same_method {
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

fn resolve_config(c: &ConfigSpec, plan: &PlanFile, earlier: &[StudyConfig]) -> Result<StudyConfig, String> {
    if let Some(parent) = &c.rescore {
        return resolve_rescore(c, parent, earlier);
    }
    let baseline = match c.method.as_str() {
        "icp" => Some(Method::Icp(cmflow_eval::IcpConfig::default())),
        "ego-oracle" => Some(Method::EgoOracle),
        "graph-prior" => Some(Method::GraphPrior(cmflow_eval::GraphPriorConfig::default())),
        "doppler" => Some(Method::Doppler(DopplerEgoConfig {
            rotation: doppler_rotation(c)?,
            ..DopplerEgoConfig::default()
        })),
        _ => None,
    };
    if let Some(method) = baseline {
        if c.ego.is_some() {
            return Err("ego applies to learned methods only".into());
        }
        if !c.train.is_empty() {
            let keys: Vec<&str> = c.train.keys().map(String::as_str).collect();
            return Err(format!("{keys:?}: training options apply to learned methods only"));
        }
        return Ok(StudyConfig {
            name: c.name.clone(),
            recipe: Recipe::Baseline(method),
            seeds: vec![0],
            doppler_ego: None,
            trains_as: c.name.clone(),
        });
    }
    let seeds = c.seeds.clone().unwrap_or_else(|| plan.seeds.clone());
    if seeds.is_empty() {
        return Err("no seeds".into());
    }
    let mut cfg = train_config(c.method.parse()?, &plan.train, &c.train)?;
    if c.doppler_rotation.is_some() {
        cfg.doppler.rotation = doppler_rotation(c)?;
    }
    cfg.validate().map_err(|e| e.to_string())?;
    Ok(StudyConfig {
        name: c.name.clone(),
        recipe: Recipe::Train(Box::new(cfg)),
        seeds,
        doppler_ego: doppler_ego(c)?,
        trains_as: c.name.clone(),
    })
}

/// Keys a plan may not set: the method gives the model, the seeds give the seed.
fn check_train_keys(table: &toml::Table) -> Result<(), String> {
    for (key, instead) in [("model", "method"), ("seed", "seeds")] {
        if table.contains_key(key) {
            return Err(format!(
                "{key} is set by the config's {instead}, not as a training option"
            ));
        }
    }
    Ok(())
}

/// `model`'s [`TrainConfig`] default, then the plan's `[train]` keys, then the config's own.
/// An unknown key or a wrong value is an error naming it.
fn train_config(model: ModelKind, plan: &toml::Table, own: &toml::Table) -> Result<TrainConfig, String> {
    check_train_keys(own)?;
    let mut value = serde_json::to_value(TrainConfig::default().with_model(model)).map_err(|e| e.to_string())?;
    let defaults = value.clone();
    for table in [plan, own] {
        for (key, item) in table {
            merge(&mut value[key.as_str()], training_option(key, item)?);
        }
    }
    serde_json::from_value(value).map_err(|e| {
        // serde names a bad value, not its key: find the key that alone fails on the defaults.
        let fails_alone = |(key, item): &(&String, &toml::Value)| {
            let mut alone = defaults.clone();
            training_option(key, item).map_or(true, |option| {
                merge(&mut alone[key.as_str()], option);
                serde_json::from_value::<TrainConfig>(alone).is_err()
            })
        };
        match plan.iter().chain(own).find(fails_alone) {
            Some((key, _)) => format!("training option {key}: {e}"),
            None => format!("training options: {e}"),
        }
    })
}

/// One training option as [`TrainConfig`] reads it (`supervision` may be written as text).
fn training_option(key: &str, item: &toml::Value) -> Result<Value, String> {
    match (key, item) {
        ("supervision", toml::Value::String(text)) => {
            let supervision: Supervision = text.parse()?;
            serde_json::to_value(supervision).map_err(|e| e.to_string())
        }
        _ => serde_json::to_value(item).map_err(|e| format!("{key}: {e}")),
    }
}

/// Writes `patch` over `base`, table by table (so `loss_weights = { opt = 2.0 }` keeps the
/// other weights).
fn merge(base: &mut Value, patch: Value) {
    match (base, patch) {
        (Value::Object(base), Value::Object(patch)) => {
            for (key, item) in patch {
                merge(base.entry(key).or_insert(Value::Null), item);
            }
        }
        (base, patch) => *base = patch,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use cmflow_nn::SizePreset;
    use cmflow_nn::loss::LossWeights;
    use cmflow_supervision::Compat;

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
            (&fig6.store, &fig6.splits, &fig6.seeds, &fig6.train),
            (&paper.store, &paper.splits, &paper.seeds, &paper.train)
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

    /// The v2 study's learned configs train as they did when the plan's defaults were its own
    /// (small network, batch 16, lr 1e-3, fixed compat): its committed rows stay valid.
    #[test]
    fn the_v2_plan_trains_as_registered() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../studies");
        let plan = Plan::read(&dir.join("paper-v2.toml")).unwrap();
        let learned: Vec<_> = plan
            .configs
            .iter()
            .filter_map(|c| c.recipe.train_config().map(|t| (c, t)))
            .collect();
        assert_eq!(learned.len(), 14);
        for (c, t) in learned {
            let defaults = TrainConfig::default();
            assert_eq!(
                (t.size, t.epochs, t.patience, t.batch_size, t.lr, t.points),
                (SizePreset::Small, 40, Some(4), 16, 1e-3, 256),
                "{}",
                c.name
            );
            assert_eq!(
                (t.compat, t.doppler, t.camera.clone()),
                (Compat::Fixed, defaults.doppler, None)
            );
            if t.model == ModelKind::Raflow {
                assert_eq!(t.supervision, Supervision::NONE, "{}", c.name);
            }
        }
    }

    #[test]
    fn training_options_are_train_configs_keys_layered_default_plan_config() {
        let plan = parse(
            r#"
store = "store"
seeds = [3, 4]
[train]
epochs = 7
loss_weights = { opt = 2.5 }
[[config]]
name = "a"
method = "cmflow-t"
train_fraction = 0.5
epochs = 9
[[config]]
name = "r"
method = "raflow"
[[config]]
name = "t"
method = "cmflow"
supervision = "o,l"
size = "small"
"#,
        )
        .unwrap();
        assert_eq!(plan.store, Path::new("/plans/store"));
        assert_eq!(plan.splits, [Split::Test]);
        let train = |i: usize| plan.configs[i].recipe.train_config().unwrap().clone();
        let defaults = TrainConfig::default();
        let a = train(0);
        assert_eq!(
            (a.model, a.supervision, a.size, a.epochs, a.train_fraction),
            (ModelKind::CmflowT, Supervision::ALL, defaults.size, 9, Some(0.5))
        );
        let weights = LossWeights {
            opt: 2.5,
            ..defaults.loss_weights
        };
        assert_eq!(a.loss_weights, weights);
        let r = train(1);
        assert_eq!((r.supervision, r.epochs), (Supervision::NONE, 7));
        let t = train(2);
        assert_eq!((t.supervision, t.size), ("o,l".parse().unwrap(), SizePreset::Small));
        assert_eq!(plan.runs().len(), 6);
    }

    #[test]
    fn bad_plans_are_refused_naming_the_config_and_the_key() {
        let plan = |train: &str, config: &str| {
            format!("store = \"s\"\nseeds = [1]\n{train}\n[[config]]\nname = \"x\"\nmethod = \"cmflow\"\n{config}\n")
        };
        for (bad, needles) in [
            (
                "store = \"s\"\nseeds = [1]\n[[config]]\nname = \"x\"\nmethod = \"pointnet\"\n".to_string(),
                vec!["x"],
            ),
            (plan("reference = \"y\"", ""), vec!["reference"]),
            (plan("", "[[config]]\nname = \"x\"\nmethod = \"icp\""), vec!["twice"]),
            (plan("", "seeds = []"), vec!["no seeds"]),
            (plan("", "epoch = 3"), vec!["\"x\"", "epoch"]),
            (plan("[train]\nbatchsize = 3", ""), vec!["batchsize"]),
            (plan("", "seed = 3"), vec!["seed", "seeds"]),
            (plan("[train]\nmodel = \"raflow\"", ""), vec!["[train]", "model"]),
            (plan("", "size = \"huge\""), vec!["size"]),
            (plan("", "supervision = \"o,x\""), vec!["\"x\""]),
            (plan("", "batch_size = 0"), vec!["batch"]),
            (
                plan("", "[[config]]\nname = \"i\"\nmethod = \"icp\"\nepochs = 3"),
                vec!["\"i\"", "learned methods only"],
            ),
            (
                plan(
                    "",
                    "[[config]]\nname = \"y\"\nmethod = \"cmflow\"\nrescore = \"x\"\nepochs = 3",
                ),
                vec!["\"y\"", "rescore"],
            ),
        ] {
            let err = parse(&bad).unwrap_err();
            for needle in needles {
                assert!(err.contains(needle), "{needle}: {err}");
            }
        }
    }
}
