//! Clips (contiguous frame ranges) and the train/val/test split.
//!
//! The built-in table is CMFlow's split of View-of-Delft (SPEC §1.1): 24 clips; train 13 clips
//! / 4649 pairs, val 4 / 1292, test 7 / 2717. A user can pass their own in TOML:
//!
//! ```toml
//! [clips]            # name = inclusive range of 5-digit frame ids
//! delft_1 = { first = 0, last = 543 }
//! [splits]
//! train = ["delft_2"]
//! val = ["delft_1"]
//! test = ["delft_4"]
//! ```

use std::collections::BTreeMap;
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::fsutil::{read_text, write_atomic};
use crate::{FrameId, Result, VodError};

/// An inclusive range of frame ids.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct ClipRange {
    pub first: FrameId,
    pub last: FrameId,
}

impl ClipRange {
    /// The frames, in order.
    pub fn frames(&self) -> Vec<FrameId> {
        (self.first..=self.last).collect()
    }
    /// Number of frame pairs `(i, i+1)` in the clip.
    pub fn pairs(&self) -> usize {
        (self.last - self.first) as usize
    }
}

/// A named split.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Split {
    Train,
    Val,
    Test,
}

impl Split {
    pub const ALL: [Split; 3] = [Split::Train, Split::Val, Split::Test];

    pub fn name(&self) -> &'static str {
        match self {
            Split::Train => "train",
            Split::Val => "val",
            Split::Test => "test",
        }
    }

    /// Val and test carry annotated boxes (ground truth); train uses cross-modal supervision.
    pub fn is_labelled(&self) -> bool {
        !matches!(self, Split::Train)
    }
}

impl std::str::FromStr for Split {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        match s {
            "train" => Ok(Split::Train),
            "val" => Ok(Split::Val),
            "test" => Ok(Split::Test),
            other => Err(format!("unknown split {other:?} (expected train, val or test)")),
        }
    }
}

impl std::fmt::Display for Split {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct SplitLists {
    #[serde(default)]
    train: Vec<String>,
    #[serde(default)]
    val: Vec<String>,
    #[serde(default)]
    test: Vec<String>,
}

/// Clips and which split each belongs to.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ClipSet {
    clips: BTreeMap<String, ClipRange>,
    splits: SplitLists,
}

impl ClipSet {
    /// Builds and validates: ranges non-empty and non-overlapping, every split clip defined,
    /// no clip in two splits.
    pub fn new(
        clips: BTreeMap<String, ClipRange>,
        train: Vec<String>,
        val: Vec<String>,
        test: Vec<String>,
    ) -> std::result::Result<Self, String> {
        let set = Self {
            clips,
            splits: SplitLists { train, val, test },
        };
        set.validate()?;
        Ok(set)
    }

    fn validate(&self) -> std::result::Result<(), String> {
        for (name, r) in &self.clips {
            if r.first > r.last {
                return Err(format!("clip {name}: first {} is after last {}", r.first, r.last));
            }
        }
        let mut ranges: Vec<(&String, &ClipRange)> = self.clips.iter().collect();
        ranges.sort_by_key(|(_, r)| r.first);
        for w in ranges.windows(2) {
            if w[1].1.first <= w[0].1.last {
                return Err(format!("clips {} and {} overlap", w[0].0, w[1].0));
            }
        }
        let mut seen = BTreeMap::new();
        for split in Split::ALL {
            for name in self.split_names(split) {
                if !self.clips.contains_key(name) {
                    return Err(format!(
                        "split {split} names clip {name:?}, which [clips] does not define"
                    ));
                }
                if let Some(other) = seen.insert(name.clone(), split) {
                    return Err(format!("clip {name} is in both {other} and {split}"));
                }
            }
        }
        Ok(())
    }

    fn split_names(&self, split: Split) -> &[String] {
        match split {
            Split::Train => &self.splits.train,
            Split::Val => &self.splits.val,
            Split::Test => &self.splits.test,
        }
    }

    /// The clips of a split, in numeric name order (`delft_2` before `delft_10`), as the
    /// official loader sorts them.
    pub fn clips_of(&self, split: Split) -> Vec<(String, ClipRange)> {
        let mut out: Vec<(String, ClipRange)> = self
            .split_names(split)
            .iter()
            .filter_map(|n| self.clips.get(n).map(|r| (n.clone(), *r)))
            .collect();
        out.sort_by_key(|(name, _)| natural_key(name));
        out
    }

    /// A clip's range by name.
    pub fn clip(&self, name: &str) -> Option<ClipRange> {
        self.clips.get(name).copied()
    }

    /// Reads a split file (TOML, see the module docs).
    pub fn read(path: &Path) -> Result<Self> {
        let text = read_text(path)?;
        let set: ClipSet =
            toml::from_str(&text).map_err(|e| VodError::format(path, format!("invalid split file: {e}")))?;
        set.validate().map_err(|m| VodError::format(path, m))?;
        Ok(set)
    }

    /// Formats as TOML.
    pub fn to_toml(&self) -> String {
        let mut text = String::from("[clips]            # name = inclusive range of 5-digit frame ids\n");
        let mut names: Vec<&String> = self.clips.keys().collect();
        names.sort_by_key(|n| natural_key(n));
        for name in names {
            let r = self.clips[name];
            text.push_str(&format!("{name} = {{ first = {}, last = {} }}\n", r.first, r.last));
        }
        text.push_str("\n[splits]\n");
        for split in Split::ALL {
            let names: Vec<String> = self
                .clips_of(split)
                .into_iter()
                .map(|(n, _)| format!("{n:?}"))
                .collect();
            text.push_str(&format!("{} = [{}]\n", split.name(), names.join(", ")));
        }
        text
    }

    /// Writes the split file atomically.
    pub fn write(&self, path: &Path) -> Result<()> {
        write_atomic(path, self.to_toml().as_bytes())
    }
}

/// Sort key that orders `delft_2` before `delft_10`.
fn natural_key(name: &str) -> (String, u64, String) {
    let digits_at = name.rfind(|c: char| !c.is_ascii_digit()).map_or(0, |i| i + 1);
    let (stem, digits) = name.split_at(digits_at);
    (stem.to_owned(), digits.parse().unwrap_or(u64::MAX), name.to_owned())
}

/// The clip list a log root may carry beside its sensor folders (the simulator writes one).
pub const LOG_SPLIT_FILE: &str = "splits.toml";

/// The clips and split of the log at `root`: `split_file` when given, else `ROOT/splits.toml`
/// when the log has one, else CMFlow's View-of-Delft split (built in). Logs which it took.
pub fn clips_of_log(root: &std::path::Path, split_file: Option<&std::path::Path>) -> Result<ClipSet> {
    let beside = root.join(LOG_SPLIT_FILE);
    match split_file {
        Some(path) => ClipSet::read(path),
        None if beside.is_file() => {
            tracing::info!("clips and split from {}", beside.display());
            ClipSet::read(&beside)
        }
        None => {
            tracing::info!("clips and split: CMFlow's View-of-Delft split (built in)");
            Ok(builtin_cmflow_clips())
        }
    }
}

/// CMFlow's clip table and split of View-of-Delft (SPEC §1.1).
pub fn builtin_cmflow_clips() -> ClipSet {
    const TABLE: [(u32, FrameId, FrameId); 24] = [
        (1, 0, 543),
        (2, 544, 1311),
        (3, 1312, 1802),
        (4, 1803, 2199),
        (6, 2200, 2531),
        (7, 2532, 2797),
        (8, 2798, 3276),
        (9, 3277, 3574),
        (10, 3575, 3609),
        (11, 3610, 4047),
        (12, 4049, 4386),
        (13, 4387, 4651),
        (14, 4652, 5085),
        (16, 6334, 6570),
        (18, 6571, 6758),
        (19, 6759, 7542),
        (20, 7543, 7899),
        (21, 7900, 8197),
        (22, 8198, 8480),
        (23, 8481, 8748),
        (24, 8749, 9095),
        (25, 9096, 9517),
        (26, 9518, 9775),
        (27, 9776, 9930),
    ];
    let names = |ids: &[u32]| ids.iter().map(|i| format!("delft_{i}")).collect::<Vec<_>>();
    let clips = TABLE
        .iter()
        .map(|&(i, first, last)| (format!("delft_{i}"), ClipRange { first, last }))
        .collect();
    ClipSet {
        clips,
        splits: SplitLists {
            train: names(&[2, 3, 7, 8, 9, 11, 13, 16, 18, 20, 21, 25, 27]),
            val: names(&[1, 10, 14, 22]),
            test: names(&[4, 6, 12, 19, 23, 24, 26]),
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn builtin_split_has_the_published_counts() {
        let set = builtin_cmflow_clips();
        set.validate().unwrap();
        let count = |s| {
            let clips = set.clips_of(s);
            (clips.len(), clips.iter().map(|(_, r)| r.pairs()).sum::<usize>())
        };
        assert_eq!(count(Split::Train), (13, 4649));
        assert_eq!(count(Split::Val), (4, 1292));
        assert_eq!(count(Split::Test), (7, 2717));
        let test: Vec<String> = set.clips_of(Split::Test).into_iter().map(|(n, _)| n).collect();
        assert_eq!(
            test,
            [
                "delft_4", "delft_6", "delft_12", "delft_19", "delft_23", "delft_24", "delft_26"
            ]
        );
    }

    #[test]
    fn builtin_table_matches_the_shipped_clip_lists() {
        let shared = crate::shared_or_skip!();
        let dir = shared.join("data/vod-cmflow/clips");
        let set = builtin_cmflow_clips();
        let mut files = 0;
        for entry in std::fs::read_dir(&dir).unwrap() {
            let path = entry.unwrap().path();
            let name = path.file_stem().unwrap().to_string_lossy().to_string();
            let frames: Vec<FrameId> = std::fs::read_to_string(&path)
                .unwrap()
                .lines()
                .filter(|l| !l.trim().is_empty())
                .map(|l| l.trim().parse().unwrap())
                .collect();
            assert_eq!(set.clip(&name).unwrap().frames(), frames, "{name}");
            files += 1;
        }
        assert_eq!(files, 24);
        let yaml = std::fs::read_to_string(shared.join("data/vod-cmflow/scene_flow_split_info.yaml")).unwrap();
        for split in Split::ALL {
            let line = yaml
                .lines()
                .find(|l| l.starts_with(&format!("{}:", split.name())))
                .unwrap();
            let listed = line.matches("delft_").count();
            let full = yaml[yaml.find(line).unwrap()..].split(']').next().unwrap().to_owned();
            for (name, _) in set.clips_of(split) {
                assert!(full.contains(&format!("'{name}'")), "{name} not in {split} of the yaml");
            }
            assert!(listed > 0);
        }
    }

    #[test]
    fn a_log_takes_the_given_file_then_its_own_then_the_builtin_split() {
        let dir = tempfile::tempdir().unwrap();
        let builtin = builtin_cmflow_clips();
        assert_eq!(clips_of_log(dir.path(), None).unwrap(), builtin);
        let one_clip = |name: &str| {
            let clips = BTreeMap::from([(name.to_owned(), ClipRange { first: 0, last: 9 })]);
            ClipSet::new(clips, vec![name.to_owned()], vec![], vec![]).unwrap()
        };
        let own = one_clip("own");
        own.write(&dir.path().join(LOG_SPLIT_FILE)).unwrap();
        assert_eq!(clips_of_log(dir.path(), None).unwrap(), own);
        let given = dir.path().join("other.toml");
        let other = one_clip("other");
        other.write(&given).unwrap();
        assert_eq!(clips_of_log(dir.path(), Some(&given)).unwrap(), other);
        assert!(clips_of_log(dir.path(), Some(&dir.path().join("missing.toml"))).is_err());
    }

    #[test]
    fn toml_round_trip_and_validation() {
        let set = builtin_cmflow_clips();
        let back: ClipSet = toml::from_str(&set.to_toml()).unwrap();
        assert_eq!(back, set);
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("split.toml");
        std::fs::write(
            &path,
            "[clips]\na = { first = 0, last = 5 }\nb = { first = 5, last = 9 }\n[splits]\ntrain = [\"a\"]\n",
        )
        .unwrap();
        assert!(ClipSet::read(&path).unwrap_err().to_string().contains("overlap"));
        std::fs::write(
            &path,
            "[clips]\na = { first = 0, last = 5 }\n[splits]\ntest = [\"zz\"]\n",
        )
        .unwrap();
        assert!(ClipSet::read(&path).unwrap_err().to_string().contains("zz"));
        std::fs::write(
            &path,
            "[clips]\na = { first = 0, last = 5 }\n[splits]\ntest = [\"a\"]\n",
        )
        .unwrap();
        let set = ClipSet::read(&path).unwrap();
        assert_eq!(set.clips_of(Split::Test).len(), 1);
        assert!(set.clips_of(Split::Train).is_empty());
    }
}
