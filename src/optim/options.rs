//! Every optimiser's settings, once: [`OptimizerOptions`] holds their values, [`SETTINGS`]
//! names each one (its flag, its Python keyword), says which optimisers read it, documents it,
//! and [`OptimizerOptions::set`] and [`OptimizerOptions::get`] read and write it by name. The
//! command line builds its flags from the list (`cli.rs`), Python takes the same names as
//! keywords, and a manifest gives the optimisers' own configurations ([`GaConfig`],
//! [`CmaesConfig`], [`LbfgsConfig`], whose defaults these are). A new setting is a field, an
//! entry of [`SETTINGS`] and an arm of `set` and `get`, all in this file.

use super::{CmaesConfig, GaConfig, LbfgsConfig, OptimizerConfig, OptimizerKind, RunPlan};
use crate::choice::Choice;
use crate::error::{Error, Result};
use crate::fitness::Mapping;

/// Every optimiser's settings as a command line or a script gives them, one list with the
/// defaults of [`GaConfig`], [`CmaesConfig`] and [`LbfgsConfig`], and the one place that turns
/// them into an [`OptimizerConfig`] ([`OptimizerOptions::config`]). `None` fields take a
/// default that depends on the optimiser or the mapping.
#[derive(Debug, Clone, PartialEq)]
pub struct OptimizerOptions {
    /// `None`: the GA, or L-BFGS for the free mapping (the only one that fits T × M genes).
    pub optimizer: Option<OptimizerKind>,
    /// The GA's P or CMA-ES's λ.
    pub pop: Option<usize>,
    pub gens: usize,
    /// `None`: 3, or 1 with the free mapping.
    pub runs: Option<usize>,
    pub seed: u64,
    pub tournament: usize,
    pub cxpb: f64,
    pub mutpb: f64,
    pub indpb: Option<f64>,
    pub mu: f64,
    pub sigma: f64,
    pub init: (f64, f64),
    pub elite: usize,
    pub sigma0: f64,
    pub x0: f64,
    /// CMA-ES with the full covariance.
    pub cma_full: bool,
    /// CMA-ES's and L-BFGS's budget per run.
    pub evals: usize,
    /// L-BFGS starts per run.
    pub starts: Option<usize>,
    /// L-BFGS: c, one gradient in evaluations (`None`: measured).
    pub grad_cost: Option<f64>,
    /// L-BFGS, free mapping: μ of the smoothing preconditioner.
    pub precondition: Option<f64>,
}

impl Default for OptimizerOptions {
    fn default() -> Self {
        let (ga, cmaes, lbfgs) = (
            GaConfig::default(),
            CmaesConfig::default(),
            LbfgsConfig::default(),
        );
        OptimizerOptions {
            optimizer: None,
            pop: None,
            gens: ga.gens,
            runs: None,
            seed: RunPlan::default().seed,
            tournament: ga.tournament,
            cxpb: ga.cxpb,
            mutpb: ga.mutpb,
            indpb: ga.indpb,
            mu: ga.mu,
            sigma: ga.sigma,
            init: ga.init,
            elite: ga.elite,
            sigma0: cmaes.sigma0,
            x0: cmaes.x0,
            cma_full: cmaes.full,
            evals: lbfgs.evals,
            starts: None,
            grad_cost: None,
            precondition: None,
        }
    }
}

/// What kind of value a setting takes, and so how a command line or a script spells it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SettingKind {
    /// A whole number ≥ 0 (a count, a size, a seed).
    Count,
    /// A real number, negative ones too.
    Number,
    /// A switch: given means true.
    Flag,
    /// A range `lo,hi` of two numbers.
    Range,
    /// An optimiser's name ([`OptimizerKind`]).
    Optimizer,
}

/// One optimiser setting: its name (the [`OptimizerOptions`] field, the Python keyword, and
/// with `-` for `_` the command-line flag), its kind, the optimisers that read it (all when
/// empty) and what it does.
#[derive(Debug, Clone, Copy)]
pub struct Setting {
    pub name: &'static str,
    pub kind: SettingKind,
    pub used_by: &'static [OptimizerKind],
    /// One line for `--help`, with `[default: …]` where the default depends on the optimiser
    /// or the mapping (the others are shown from [`OptimizerOptions::default`]).
    pub doc: &'static str,
}

impl Setting {
    /// The command-line flag, without its dashes.
    pub fn flag(&self) -> String {
        self.name.replace('_', "-")
    }

    /// Whether `kind` reads this setting.
    pub fn used_by(&self, kind: OptimizerKind) -> bool {
        self.used_by.is_empty() || self.used_by.contains(&kind)
    }

    /// The setting called `name`.
    pub fn named(name: &str) -> Option<&'static Setting> {
        SETTINGS.iter().find(|s| s.name == name)
    }
}

use OptimizerKind::{Cmaes as CMAES, Ga as GA, Lbfgs as LBFGS};
use SettingKind::{Count, Flag, Number, Optimizer, Range};

/// Every optimiser setting, in the order `--help` lists them.
pub const SETTINGS: &[Setting] = &[
    Setting {
        name: "optimizer",
        kind: Optimizer,
        used_by: &[],
        doc: "Optimiser: `ga` (the thesis' method), `cmaes` or `lbfgs` (§13) [default: ga; \
              lbfgs, the only one for --mapping free]",
    },
    Setting {
        name: "pop",
        kind: Count,
        used_by: &[GA, CMAES],
        doc: "Population: the GA's P (default 300) or CMA-ES's λ (default 64)",
    },
    Setting {
        name: "gens",
        kind: Count,
        used_by: &[GA],
        doc: "GA generations after the initial population",
    },
    Setting {
        name: "runs",
        kind: Count,
        used_by: &[],
        doc: "Independent runs, seeds seed, seed + 1, … [default: 3; 1 with --mapping free]",
    },
    Setting {
        name: "seed",
        kind: Count,
        used_by: &[],
        doc: "Seed of the first run (run r uses seed + r)",
    },
    Setting {
        name: "tournament",
        kind: Count,
        used_by: &[GA],
        doc: "GA tournament size k",
    },
    Setting {
        name: "cxpb",
        kind: Number,
        used_by: &[GA],
        doc: "GA: probability that a pair of offspring is crossed over",
    },
    Setting {
        name: "mutpb",
        kind: Number,
        used_by: &[GA],
        doc: "GA: probability that an offspring is mutated",
    },
    Setting {
        name: "indpb",
        kind: Number,
        used_by: &[GA],
        doc: "Per-gene mutation probability (default 1/L)",
    },
    Setting {
        name: "mu",
        kind: Number,
        used_by: &[GA],
        doc: "Mean of the Gaussian mutation noise",
    },
    Setting {
        name: "sigma",
        kind: Number,
        used_by: &[GA],
        doc: "Standard deviation of the Gaussian mutation noise",
    },
    Setting {
        name: "init",
        kind: Range,
        used_by: &[GA],
        doc: "Initial gene range `lo,hi`",
    },
    Setting {
        name: "elite",
        kind: Count,
        used_by: &[GA],
        doc: "GA: best individuals of the old population carried over the worst offspring",
    },
    Setting {
        name: "sigma0",
        kind: Number,
        used_by: &[CMAES],
        doc: "CMA-ES initial step size σ₀",
    },
    Setting {
        name: "x0",
        kind: Number,
        used_by: &[CMAES],
        doc: "CMA-ES start: every gene of x₀",
    },
    Setting {
        name: "cma_full",
        kind: Flag,
        used_by: &[CMAES],
        doc: "CMA-ES with the full covariance matrix (default: sep-CMA-ES, diagonal)",
    },
    Setting {
        name: "evals",
        kind: Count,
        used_by: &[CMAES, LBFGS],
        doc: "CMA-ES and L-BFGS budget per run, in fitness evaluations (L-BFGS: nevals + \
              c·ngrads); default 8,192: what the thesis GA spends",
    },
    Setting {
        name: "starts",
        kind: Count,
        used_by: &[LBFGS],
        doc: "L-BFGS starts per run: x₀ = 0 (bias at the home pose), then alternately uniform \
              [−2, 2] and [−50, 50] around it (§13; the wide ones reach the basins of the small \
              problems) [default: 4; with --mapping free 1, at the home pose or --init-from, \
              with --runs 1]",
    },
    Setting {
        name: "grad_cost",
        kind: Number,
        used_by: &[LBFGS],
        doc: "L-BFGS: the cost c of one gradient in evaluations (default: measured on the \
              backend at start-up, and recorded; give it to make the budget, and so the \
              result, reproducible)",
    },
    Setting {
        name: "precondition",
        kind: Number,
        used_by: &[LBFGS],
        doc: "L-BFGS with --mapping free: μ of the smoothing preconditioner (I + μ D₂ᵀD₂)⁻¹ \
              along the frames, D₂ the second difference (0: plain L-BFGS) [default: 1600]",
    },
];

/// `text` as a setting's value of type `T`, or an error naming the setting.
fn parse<T: std::str::FromStr>(name: &str, text: &str, what: &str) -> Result<T> {
    text.trim()
        .parse()
        .map_err(|_| Error::param(name, text, format!("expected {what}")))
}

/// `lo,hi` as two numbers.
fn parse_range(name: &str, text: &str) -> Result<(f64, f64)> {
    let parts: Vec<&str> = text.split(',').map(str::trim).collect();
    match parts.as_slice() {
        [a, b] => match (a.parse::<f64>(), b.parse::<f64>()) {
            (Ok(a), Ok(b)) => Ok((a, b)),
            _ => Err(Error::param(name, text, "expected two numbers `lo,hi`")),
        },
        _ => Err(Error::param(name, text, "expected `lo,hi`")),
    }
}

/// A number as [`OptimizerOptions::get`] writes it: the shortest text that reads back the
/// same f64.
fn number(x: f64) -> String {
    format!("{x:?}")
}

impl OptimizerOptions {
    /// Sets the setting called `name` from its text (a flag's `true` or `false`, a range's
    /// `lo,hi`); values are checked when a configuration is made ([`OptimizerOptions::config`]),
    /// types here. An unknown name is an error listing the known ones.
    pub fn set(&mut self, name: &str, text: &str) -> Result<()> {
        let count = |text: &str| parse::<usize>(name, text, "a whole number ≥ 0");
        let real = |text: &str| parse::<f64>(name, text, "a number");
        match name {
            "optimizer" => {
                self.optimizer =
                    Some(OptimizerKind::parse(text).map_err(|e| Error::param(name, text, e))?)
            }
            "pop" => self.pop = Some(count(text)?),
            "gens" => self.gens = count(text)?,
            "runs" => self.runs = Some(count(text)?),
            "seed" => self.seed = parse(name, text, "a whole number ≥ 0")?,
            "tournament" => self.tournament = count(text)?,
            "cxpb" => self.cxpb = real(text)?,
            "mutpb" => self.mutpb = real(text)?,
            "indpb" => self.indpb = Some(real(text)?),
            "mu" => self.mu = real(text)?,
            "sigma" => self.sigma = real(text)?,
            "init" => self.init = parse_range(name, text)?,
            "elite" => self.elite = count(text)?,
            "sigma0" => self.sigma0 = real(text)?,
            "x0" => self.x0 = real(text)?,
            "cma_full" => self.cma_full = parse(name, text, "true or false")?,
            "evals" => self.evals = count(text)?,
            "starts" => self.starts = Some(count(text)?),
            "grad_cost" => self.grad_cost = Some(real(text)?),
            "precondition" => self.precondition = Some(real(text)?),
            _ => {
                let names: Vec<&str> = SETTINGS.iter().map(|s| s.name).collect();
                return Err(Error::param(
                    "setting",
                    name,
                    format!(
                        "is not an optimiser setting (they are: {})",
                        names.join(", ")
                    ),
                ));
            }
        }
        Ok(())
    }

    /// The setting called `name` as [`OptimizerOptions::set`] reads it, or `None` where it is
    /// not set (its default then depends on the optimiser or the mapping) or unknown.
    pub fn get(&self, name: &str) -> Option<String> {
        Some(match name {
            "optimizer" => self.optimizer?.name().to_string(),
            "pop" => self.pop?.to_string(),
            "gens" => self.gens.to_string(),
            "runs" => self.runs?.to_string(),
            "seed" => self.seed.to_string(),
            "tournament" => self.tournament.to_string(),
            "cxpb" => number(self.cxpb),
            "mutpb" => number(self.mutpb),
            "indpb" => number(self.indpb?),
            "mu" => number(self.mu),
            "sigma" => number(self.sigma),
            "init" => format!("{},{}", number(self.init.0), number(self.init.1)),
            "elite" => self.elite.to_string(),
            "sigma0" => number(self.sigma0),
            "x0" => number(self.x0),
            "cma_full" => self.cma_full.to_string(),
            "evals" => self.evals.to_string(),
            "starts" => self.starts?.to_string(),
            "grad_cost" => number(self.grad_cost?),
            "precondition" => number(self.precondition?),
            _ => return None,
        })
    }

    /// The runs and seeds these options ask for, for genomes of `mapping` (checked).
    pub fn plan(&self, mapping: Mapping) -> Result<RunPlan> {
        let plan = RunPlan::for_mapping(mapping, self.runs, self.seed);
        plan.validate()?;
        Ok(plan)
    }

    /// The configuration these options describe for genomes of `mapping`. Every option is
    /// checked, also those of the optimisers not chosen.
    pub fn config(&self, mapping: Mapping) -> Result<OptimizerConfig> {
        let ga = GaConfig {
            pop: self.pop.unwrap_or(GaConfig::default().pop),
            gens: self.gens,
            tournament: self.tournament,
            cxpb: self.cxpb,
            mutpb: self.mutpb,
            indpb: self.indpb,
            mu: self.mu,
            sigma: self.sigma,
            init: self.init,
            elite: self.elite,
        };
        ga.validate_values()?;
        let cmaes = CmaesConfig {
            pop: self.pop.unwrap_or(CmaesConfig::default().pop),
            sigma0: self.sigma0,
            x0: self.x0,
            full: self.cma_full,
            evals: self.evals,
            ..CmaesConfig::default()
        };
        cmaes.validate_values()?;
        let free = mapping == Mapping::Free;
        if self.precondition.is_some() && !free {
            return Err(crate::Error::param(
                "precondition",
                self.precondition.unwrap_or_default(),
                "smooths L-BFGS's steps along a trajectory's frames: it needs --mapping free",
            ));
        }
        let base = if free {
            LbfgsConfig::default().for_free()
        } else {
            LbfgsConfig::default()
        };
        let lbfgs = LbfgsConfig {
            starts: self.starts.unwrap_or(base.starts),
            evals: self.evals,
            grad_cost: self.grad_cost,
            precondition: self.precondition.unwrap_or(base.precondition),
            ..base
        };
        let default = if free {
            OptimizerKind::Lbfgs
        } else {
            OptimizerKind::Ga
        };
        Ok(match self.optimizer.unwrap_or(default) {
            OptimizerKind::Ga => OptimizerConfig::Ga(ga),
            OptimizerKind::Cmaes => OptimizerConfig::Cmaes(cmaes),
            OptimizerKind::Lbfgs => OptimizerConfig::Lbfgs(lbfgs),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every setting reads back what it wrote, and `set` and `get` know exactly the names of
    /// [`SETTINGS`]: a setting added to the struct but not to the list (or the other way
    /// round) fails here.
    #[test]
    fn every_setting_round_trips_by_name() {
        let mut o = OptimizerOptions::default();
        let values = [
            ("optimizer", "cmaes"),
            ("pop", "17"),
            ("gens", "3"),
            ("runs", "2"),
            ("seed", "18446744073709551615"),
            ("tournament", "5"),
            ("cxpb", "0.25"),
            ("mutpb", "0.125"),
            ("indpb", "0.0625"),
            ("mu", "-0.5"),
            ("sigma", "0.1"),
            ("init", "-3.0,4.5"),
            ("elite", "2"),
            ("sigma0", "0.7"),
            ("x0", "-1.0"),
            ("cma_full", "true"),
            ("evals", "999"),
            ("starts", "6"),
            ("grad_cost", "2.5"),
            ("precondition", "10.0"),
        ];
        let names: Vec<&str> = SETTINGS.iter().map(|s| s.name).collect();
        assert_eq!(
            names,
            values.map(|v| v.0),
            "SETTINGS and this test list differ"
        );
        for (name, text) in values {
            o.set(name, text).unwrap();
            assert_eq!(o.get(name).as_deref(), Some(text), "{name}");
        }
        assert!(o.set("popsize", "3").is_err());
        assert_eq!(o.get("popsize"), None);
        assert!(o.set("pop", "-1").unwrap_err().to_string().contains("pop"));
        assert!(o.set("init", "1").is_err());
    }

    /// The defaults `get` shows are the optimisers' own.
    #[test]
    fn defaults_are_the_optimisers() {
        let o = OptimizerOptions::default();
        assert_eq!(o.get("gens"), Some(GaConfig::default().gens.to_string()));
        assert_eq!(o.get("sigma0"), Some(number(CmaesConfig::default().sigma0)));
        assert_eq!(
            o.get("evals"),
            Some(LbfgsConfig::default().evals.to_string())
        );
        assert_eq!(o.get("pop"), None);
    }
}
