//! `dualarm config-diff LOG_A LOG_B`: what two recorded runs read differently. Each log's
//! first LAUNCH_CONFIG gives the launch file and every config text the run read (with its
//! `--set` overrides applied); files are matched by their recorded path and compared leaf by
//! leaf ([`dualarm_config::ron_tree::flatten`]): comments, layout and number spelling
//! (`0.05` or `5e-2`) are not differences, a changed, added or removed key is.

use std::collections::BTreeMap;
use std::fmt;
use std::path::Path;

use anyhow::anyhow;
use dualarm_config::ron_tree;
use lcmtypes::dualarm::LaunchConfig;

use crate::recorded::{older_format_error, scan};

/// One key (or a whole file) that differs.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Difference {
    /// The recorded path (relative to the launch file's folder; the launch file as given).
    pub file: String,
    /// Dotted key path; empty when the whole file is in one run only.
    pub key: String,
    /// The value in run A and in run B; `None`: not there.
    pub a: Option<String>,
    pub b: Option<String>,
}

impl fmt::Display for Difference {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let side = |v: &Option<String>| v.clone().unwrap_or_else(|| "(absent)".into());
        if self.key.is_empty() {
            let which = if self.a.is_some() { "A" } else { "B" };
            write!(f, "{}: read by run {which} only", self.file)
        } else {
            write!(
                f,
                "{}: {}: {} -> {}",
                self.file,
                self.key,
                side(&self.a),
                side(&self.b)
            )
        }
    }
}

/// The launch file and every config file of a LAUNCH_CONFIG, as (path, text).
pub fn texts(config: &LaunchConfig) -> Vec<(String, String)> {
    std::iter::once((config.launch_path.clone(), config.launch_text.clone()))
        .chain(
            config
                .files
                .iter()
                .map(|f| (f.path.clone(), f.text.clone())),
        )
        .collect()
}

/// The same number written two ways is the same value.
fn same(a: &str, b: &str) -> bool {
    a == b
        || matches!((a.parse::<f64>(), b.parse::<f64>()), (Ok(x), Ok(y)) if x == y)
        || unit_value(a)
            .zip(unit_value(b))
            .is_some_and(|((ua, x), (ub, y))| ua == ub && x == y)
}

/// `Deg(10)` → ("Deg", 10.0).
fn unit_value(v: &str) -> Option<(&str, f64)> {
    let (unit, rest) = v.split_once('(')?;
    Some((unit, rest.strip_suffix(')')?.parse().ok()?))
}

/// Every difference between run A's files and run B's, by file (A's order, then B's own),
/// then by key in file order.
pub fn diff(a: &[(String, String)], b: &[(String, String)]) -> anyhow::Result<Vec<Difference>> {
    let mut out = Vec::new();
    let flat = |path: &str, text: &str| {
        ron_tree::flatten(text).map_err(|e| anyhow!("{path}: the recorded text does not scan: {e}"))
    };
    for (path, text_a) in a {
        let Some((_, text_b)) = b.iter().find(|(p, _)| p == path) else {
            out.push(Difference {
                file: path.clone(),
                key: String::new(),
                a: Some(String::new()),
                b: None,
            });
            continue;
        };
        if text_a == text_b {
            continue;
        }
        let leaves_a = flat(path, text_a)?;
        let leaves_b: BTreeMap<String, String> = flat(path, text_b)?.into_iter().collect();
        for (key, va) in &leaves_a {
            match leaves_b.get(key) {
                Some(vb) if same(va, vb) => {}
                vb => out.push(Difference {
                    file: path.clone(),
                    key: key.clone(),
                    a: Some(va.clone()),
                    b: vb.cloned(),
                }),
            }
        }
        for (key, vb) in flat(path, text_b)? {
            if !leaves_a.iter().any(|(k, _)| *k == key) {
                out.push(Difference {
                    file: path.clone(),
                    key,
                    a: None,
                    b: Some(vb),
                });
            }
        }
    }
    for (path, _) in b {
        if !a.iter().any(|(p, _)| p == path) {
            out.push(Difference {
                file: path.clone(),
                key: String::new(),
                a: None,
                b: Some(String::new()),
            });
        }
    }
    Ok(out)
}

fn launch_config(log: &Path) -> anyhow::Result<LaunchConfig> {
    let found = scan(log)?;
    match found.config {
        Some(c) => Ok(c),
        None if found.older_format > 0 => Err(older_format_error(log, found.older_format)),
        None => Err(anyhow!(
            "{}: no LAUNCH_CONFIG in the log (record with `dualarm launch --record`)",
            log.display()
        )),
    }
}

/// `dualarm config-diff`: prints the differences; exit 0 when the runs read the same
/// configuration, 1 when they differ (as diff(1)).
pub fn main(log_a: &Path, log_b: &Path) -> anyhow::Result<i32> {
    let (a, b) = (launch_config(log_a)?, launch_config(log_b)?);
    println!(
        "A: {} (launch {}, stack {})",
        log_a.display(),
        a.launch_name,
        a.stack_id
    );
    println!(
        "B: {} (launch {}, stack {})",
        log_b.display(),
        b.launch_name,
        b.stack_id
    );
    let differences = diff(&texts(&a), &texts(&b))?;
    for d in &differences {
        println!("{d}");
    }
    match differences.len() {
        0 => {
            println!("the same configuration");
            Ok(0)
        }
        n => {
            println!("{n} difference{}", if n == 1 { "" } else { "s" });
            Ok(1)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn files(list: &[(&str, &str)]) -> Vec<(String, String)> {
        list.iter()
            .map(|(p, t)| (p.to_string(), t.to_string()))
            .collect()
    }

    #[test]
    fn changed_added_and_removed_keys_and_files_are_named_layout_is_not() {
        let a = files(&[
            ("l.ron", "(name: \"x\")"),
            (
                "s.ron",
                "// a\n(gains: (k: 0.05, m: 2), initial: [Deg([90, 10])], old: 1)",
            ),
            ("only_a.ron", "(x: 1)"),
        ]);
        let b = files(&[
            ("l.ron", "(name: \"x\") // the same"),
            (
                "s.ron",
                "(\n  gains: (k: 5e-2, m: 3),\n  initial: [Deg([90, 11])],\n  new: true,\n)",
            ),
            ("only_b.ron", "(x: 1)"),
        ]);
        let d = diff(&a, &b).unwrap();
        let shown: Vec<String> = d.iter().map(|d| d.to_string()).collect();
        assert_eq!(
            shown,
            [
                "s.ron: gains.m: 2 -> 3",
                "s.ron: initial[0][1]: Deg(10) -> Deg(11)",
                "s.ron: old: 1 -> (absent)",
                "s.ron: new: (absent) -> true",
                "only_a.ron: read by run A only",
                "only_b.ron: read by run B only",
            ]
        );
        assert!(diff(&a, &a).unwrap().is_empty());
    }
}
