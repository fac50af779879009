//! Command-line interface: clap derive structs, turned into validated configurations before
//! any work starts.

use std::path::PathBuf;

use clap::{Args, Parser, Subcommand};

use clap::builder::{PossibleValuesParser, TypedValueParser};

use mocap_retarget::backend::BackendKind;
use mocap_retarget::choice::Choice;
use mocap_retarget::export::ExportFormat;
use mocap_retarget::feasibility::{Constraints, FeasibilityParams};
use mocap_retarget::fitness::{FitnessKind, FitnessParams, JlMode, Mapping, VelocityMode};
use mocap_retarget::mocap::{AngleMode, FeatureOptions, LoadOptions, RootMode, Scale, UpAxis};
use mocap_retarget::optim::{
    OptimizerConfig, OptimizerKind, OptimizerOptions, Ranking, RunPlan, Setting, SettingKind,
    SETTINGS,
};
use mocap_retarget::run::RunSpec;
use mocap_retarget::spec::ProblemSpec;

/// A clap parser for a library [`Choice`]: its names are the possible values (listed in
/// `--help` and in errors).
fn choice<T: Choice + Send + Sync + Clone>() -> impl TypedValueParser<Value = T> {
    PossibleValuesParser::new(T::ALL.iter().map(|v| v.name()))
        .map(|s| T::parse(&s).expect("clap accepted one of the possible values"))
}

#[derive(Debug, Parser)]
#[command(
    name = "mocap-retarget",
    version,
    about = "Map human motion capture onto a robot arm: a weight matrix optimised by a GA, \
             CMA-ES or L-BFGS, evaluated on the GPU or SIMD CPU, retimed and checked for a \
             controller"
)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Summarise a motion file: format, rate, frames, labels and their missing samples.
    Inspect(InspectArgs),
    /// Write the labelled trajectories as CSV (metres) or OpenSim TRC (mm).
    Export(ExportArgs),
    /// Print or write the per-frame q, q̇ and θ of a marker set (§3–§5).
    Features(FeaturesArgs),
    /// Optimise W (GA, CMA-ES or L-BFGS) and write a results folder.
    Optimize(Box<OptimizeArgs>),
    /// Evaluate a given weight matrix (or the one-to-one mapping) on a motion.
    Evaluate(EvaluateArgs),
    /// A short real optimisation on the bundled HDM05 motion.
    Demo(DemoArgs),
    /// Write a synthetic articulated human motion (HDM05 labels) as C3D.
    Synth(SynthArgs),
    /// Time population evaluations on each backend.
    Bench(BenchArgs),
    /// Run GA, CMA-ES (sep and full) and L-BFGS on one problem over the same seeds and write
    /// a table at equal wall time and equal nevals + c·ngrads, with a fitness-vs-time plot (§13).
    Compare(CompareArgs),
    /// Play an optimised trajectory back in a rapier3d simulation of the arm (§9).
    Playback(PlaybackArgs),
    /// Apply a W found earlier to another take (§11): trajectory, §6 metrics, §10 report and the
    /// executable verdict, with the marker set, robot and options the W was optimised with.
    Retarget(RetargetArgs),
    /// Resample a results folder's (or a trajectory.csv's) joint trajectory for a controller
    /// (§11): csv, json, ROS 2 JointTrajectory YAML or a URScript program.
    ExportTrajectory(ExportTrajectoryArgs),
    /// Show a marker set: `markers show PRESET [--toml]` prints it as a TOML file to start a
    /// custom set from.
    Markers {
        #[command(subcommand)]
        sub: MarkersSub,
    },
    /// List the GPU adapters wgpu sees (and which one `--backend auto` would use).
    Devices(DevicesArgs),
    /// Write the plots (SVG) and the 3-D viewer (viewer.html) of a results folder.
    Report(ReportArgs),
    /// Run a results folder's W live (§17): frames from a replayed take, a Qualisys QTM or
    /// OSC in; commands within the arm's limits out to a UR controller (RTDE), OSC or CSV;
    /// latency measured for every frame.
    Live(LiveArgs),
    /// A test double of Qualisys Track Manager's real-time server: streams a take over the
    /// real protocol at its rate (§17).
    FakeQtm(FakeQtmArgs),
    /// A test double of a UR controller's RTDE interface: accepts the connection and the servo
    /// script and checks every command against the robot's limits (§17).
    FakeRtde(FakeRtdeArgs),
    /// Run an experiment grid from a manifest (or the thesis preset); `experiment merge`
    /// combines shard folders.
    Experiment(ExperimentCmd),
}

#[derive(Debug, Clone, Args)]
pub struct InspectArgs {
    #[command(flatten)]
    pub motion: MotionArgs,
    /// Print JSON instead of text.
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Clone, Args)]
pub struct ExportArgs {
    #[command(flatten)]
    pub motion: MotionArgs,
    /// Output file, `.csv` or `.trc`; `-` writes to standard output.
    pub out: PathBuf,
    /// Fill gaps (§1.3) instead of leaving missing samples empty.
    #[arg(long)]
    pub fill: bool,
    /// Output format; by default from OUT's extension (`csv` for `-`).
    #[arg(long, value_parser = ["csv", "trc"])]
    pub format: Option<String>,
}

#[derive(Debug, Clone, Args)]
pub struct FeaturesArgs {
    #[command(flatten)]
    pub motion: MotionArgs,
    #[command(flatten)]
    pub features: FeatureArgs,
    /// Robot whose reach `--scale auto` uses.
    #[arg(long, default_value = "ur5")]
    pub robot: String,
    #[arg(long, value_enum, default_value = "json")]
    pub format: OutFormat,
    /// Output file, `-` for stdout (without it: stdout unless that is a terminal).
    #[arg(long)]
    pub out: Option<PathBuf>,
}

#[derive(Debug, Clone, Args)]
pub struct EvaluateArgs {
    #[command(flatten)]
    pub motion: MotionArgs,
    #[command(flatten)]
    pub features: FeatureArgs,
    #[command(flatten)]
    pub fitness: FitnessArgs,
    /// A best.json or any JSON with a top-level `weights` (M × columns) matrix.
    #[arg(long, required_unless_present = "one_to_one")]
    pub weights: Option<PathBuf>,
    /// Evaluate W = identity (needs as many virtual markers as robot joints).
    #[arg(long, conflicts_with = "weights")]
    pub one_to_one: bool,
    #[arg(long, value_parser = choice::<BackendKind>(), default_value = "cpu-ref")]
    pub backend: BackendKind,
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Clone, Args)]
pub struct DemoArgs {
    /// Results folder (the executable mapping goes beside it, `<out>-executable`) [default:
    /// results/demo for the UR5, results/demo-<robot> for any other robot, so that demos of
    /// several robots do not replace one another].
    #[arg(long)]
    pub out: Option<PathBuf>,
    #[arg(long, value_parser = choice::<BackendKind>(), default_value = "auto")]
    pub backend: BackendKind,
    /// The robot (a preset, a DH TOML or a URDF file, as for optimize).
    #[arg(long, default_value = "ur5")]
    pub robot: String,
    #[arg(long)]
    pub quiet: bool,
}

impl DemoArgs {
    /// The results folder: `--out`, else [`mocap_retarget::run::demo_out_dir`].
    pub fn out_dir(&self) -> PathBuf {
        self.out
            .clone()
            .unwrap_or_else(|| mocap_retarget::run::demo_out_dir(&self.robot))
    }
}

#[derive(Debug, Clone, Args)]
pub struct SynthArgs {
    #[arg(long, default_value_t = 1200)]
    pub frames: usize,
    /// Number of markers (the first K of the HDM05 41-marker set, cycled beyond 41).
    #[arg(long, default_value_t = 41)]
    pub markers: usize,
    #[arg(long, default_value_t = 120.0)]
    pub fps: f64,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    #[arg(long)]
    pub out: PathBuf,
}

#[derive(Debug, Clone, Args)]
pub struct DevicesArgs {
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Clone, Args)]
pub struct ReportArgs {
    /// A results folder written by `optimize`.
    pub dir: PathBuf,
    /// The §14 retiming the viewer and the time-warp plot show (default: the one playback
    /// recorded in playback.json, else `follow`).
    #[arg(long)]
    pub retime: Option<String>,
}

#[derive(Debug, Clone, Subcommand)]
pub enum MarkersSub {
    /// Print a preset (full7, full20, full28, arm2, arm3, arm4, arm6, arm8) or a TOML set.
    Show {
        /// Preset name or TOML file.
        set: String,
        /// As a TOML marker-set file (loadable with `--markers FILE`).
        #[arg(long)]
        toml: bool,
    },
}

#[derive(Debug, Clone, Copy, clap::ValueEnum)]
pub enum OutFormat {
    Csv,
    Json,
}

/// Which motion to read and how.
#[derive(Debug, Clone, Args)]
pub struct MotionArgs {
    /// Motion file: .c3d, .amc (with its .asf beside it) or .bvh.
    pub file: PathBuf,
    /// Override the vertical axis detection (§1.4).
    #[arg(long, value_enum)]
    pub up: Option<UpArg>,
    /// Frame rate of an AMC file (default: from a `_120` suffix, else 120).
    #[arg(long)]
    pub fps: Option<f64>,
    /// ASF skeleton of an AMC file (default: found beside it).
    #[arg(long)]
    pub asf: Option<PathBuf>,
    /// Units of a BVH file (default: guessed from the skeleton height).
    #[arg(long)]
    pub units: Option<String>,
}

#[derive(Debug, Clone, Copy, clap::ValueEnum)]
pub enum UpArg {
    Y,
    Z,
}

impl MotionArgs {
    pub fn load_options(&self) -> anyhow::Result<LoadOptions> {
        let opts = LoadOptions {
            up: self.up.map(|u| match u {
                UpArg::Y => UpAxis::Y,
                UpArg::Z => UpAxis::Z,
            }),
            fps: self.fps,
            asf: self.asf.clone(),
            units: self.units.clone(),
        };
        opts.validate()?;
        Ok(opts)
    }
}

/// Marker set and feature options (§2–§5).
#[derive(Debug, Clone, Args)]
pub struct FeatureArgs {
    /// Marker set: a preset (full7, full20, full28, raw, arm2, arm3, arm4, arm6, arm8) or a TOML file.
    #[arg(long, default_value = "full20")]
    pub markers: String,
    #[arg(long, value_parser = choice::<AngleMode>(), default_value = "z")]
    pub angles: AngleMode,
    /// A positive number or `auto` (robot reach / 95th percentile of the marker extent).
    #[arg(long, default_value = "1")]
    pub scale: Scale,
    #[arg(long, value_parser = choice::<RootMode>(), default_value = "frame")]
    pub root_mode: RootMode,
    /// Where the performer's root is placed relative to the robot's base, metres, added after
    /// scaling (§3): `0,0,0.5` lifts the pelvis 0.5 m above the mounting plane.
    #[arg(long, value_parser = mocap_retarget::mocap::features::parse_root_offset,
          default_value = "0,0,0", allow_hyphen_values = true)]
    pub root_offset: [f64; 3],
    /// `auto`: optimise the root offset with the mapping (three more genes, from --root-offset,
    /// |o_i| ≤ the robot's reach; §16); the result records the offset it found.
    #[arg(long, value_parser = choice::<mocap_retarget::fitness::Place>(), default_value = "fixed")]
    pub place: mocap_retarget::fitness::Place,
    /// Skip the Butterworth smoothing of velocities.
    #[arg(long)]
    pub no_smooth: bool,
    /// Low-pass each column of θ(t) at cutoff C (fraction of Nyquist, 0 < C < 1) before W
    /// applies (§10): mocap noise otherwise becomes joint accelerations no arm can follow.
    #[arg(long)]
    pub angle_filter: Option<f64>,
    /// Affine mapping θ̂ = Wθ + b (M more genes); b starts at the robot's home pose (§10).
    #[arg(long)]
    pub bias: bool,
}

impl FeatureArgs {
    pub fn options(&self) -> FeatureOptions {
        FeatureOptions {
            angles: self.angles,
            scale: self.scale,
            root_mode: self.root_mode,
            smooth: !self.no_smooth,
            angle_filter: self.angle_filter,
            bias: self.bias,
            root_offset: self.root_offset,
        }
    }
}

/// Robot and fitness options (§6).
#[derive(Debug, Clone, Args)]
pub struct FitnessArgs {
    /// Robot: a preset (DH: ur5, ur5-thesis; the makers' URDFs: ur5-urdf, ur3, ur10, panda,
    /// iiwa14, kr6), a DH TOML file or a URDF file (§12).
    #[arg(long, default_value = "ur5")]
    pub robot: String,
    /// URDF robots: the chain's base link (default: the file's root).
    #[arg(long)]
    pub base: Option<String>,
    /// URDF robots: the chain's tip link (default: the only leaf reached through movable
    /// joints).
    #[arg(long)]
    pub tip: Option<String>,
    /// URDF robots: a TOML overlay of what URDF does not carry, `[joint.<name>]` tables with
    /// amax, radius, name, home, jl_lo, jl_hi, vmax, effort.
    #[arg(long)]
    pub robot_extra: Option<PathBuf>,
    /// Fitness function (default ejdm; `evaluate --weights best.json` defaults to the one the W
    /// was optimised for).
    #[arg(long, value_parser = choice::<FitnessKind>())]
    pub fitness: Option<FitnessKind>,
    #[arg(long, value_parser = choice::<VelocityMode>(), default_value = "weighted")]
    pub velocity: VelocityMode,
    /// λ of EJDM.
    #[arg(long, default_value_t = 1.0, allow_negative_numbers = true)]
    pub velocity_weight: f64,
    /// γ of EJDM-JL.
    #[arg(long, default_value_t = 0.5, allow_negative_numbers = true)]
    pub jl_gamma: f64,
    #[arg(long, value_parser = choice::<JlMode>(), default_value = "scale")]
    pub jl_mode: JlMode,
    /// μ of the motion term K (§16): f gains μ·mean_t (v̄_r − c·v̄_h)², the arm's mean point
    /// speed against the performer's, frame by frame; 0 leaves f as it was.
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    pub motion_weight: f64,
    /// c of K (§16): the arm's speed asked for, as a multiple of the performer's.
    #[arg(long, default_value_t = 1.0, allow_negative_numbers = true)]
    pub motion_gain: f64,
    /// λ_S of the smoothness term S (§16.3): f gains λ_S·mean_t Σ_i (θ̂''_i/amax_i)², θ̂'' the
    /// second difference × fps²; 0 leaves f as it was.
    #[arg(long = "smooth", default_value_t = 0.0, allow_negative_numbers = true)]
    pub smooth_weight: f64,
    #[command(flatten)]
    pub feasibility: FeasibilityArgs,
}

/// §10: how the violation G is computed and whether the optimiser ranks by it.
#[derive(Debug, Clone, clap::Args)]
pub struct FeasibilityArgs {
    /// Ranking: `off` (the thesis: f alone, G only reported), `strict` (Deb's rules: smaller G
    /// first, then f) or `penalty:ρ` (f + ρ·G).
    #[arg(long, default_value = "off")]
    pub feasibility: String,
    /// Kinds that count in G: a comma list of pos, vel, acc, floor, coll, or `all`.
    #[arg(long, default_value = "all")]
    pub constraints: String,
    /// k ≥ 1: the robot executes frame t at time t·k/fps (k = 2 is half speed).
    #[arg(long, default_value_t = 1.0)]
    pub time_scale: f64,
    /// Height of the mounting plane in the base frame, m (default 0).
    #[arg(long, allow_negative_numbers = true, conflicts_with = "no_floor")]
    pub floor: Option<f64>,
    /// No floor check (an arm hanging from a ceiling or on a tall pedestal).
    #[arg(long)]
    pub no_floor: bool,
}

impl FeasibilityArgs {
    /// The §10 settings.
    pub fn params(&self) -> anyhow::Result<FeasibilityParams> {
        let p = FeasibilityParams {
            constraints: Constraints::parse(&self.constraints)?,
            time_scale: self.time_scale,
            floor: if self.no_floor {
                None
            } else {
                Some(self.floor.unwrap_or(0.0))
            },
        };
        p.validate()?;
        Ok(p)
    }

    /// The ranking the optimiser uses.
    pub fn ranking(&self) -> anyhow::Result<Ranking> {
        Ok(Ranking::parse(&self.feasibility)?)
    }
}

impl FitnessArgs {
    /// The URDF options as given.
    pub fn robot_options(&self) -> mocap_retarget::robot::RobotOptions {
        mocap_retarget::robot::RobotOptions {
            base: self.base.clone(),
            tip: self.tip.clone(),
            extra: self.robot_extra.clone(),
        }
    }

    pub fn params(&self) -> FitnessParams {
        FitnessParams {
            kind: self.fitness.unwrap_or(FitnessKind::Ejdm),
            velocity: self.velocity,
            velocity_weight: self.velocity_weight,
            jl_gamma: self.jl_gamma,
            jl_mode: self.jl_mode,
            motion_weight: self.motion_weight,
            motion_gain: self.motion_gain,
            smooth_weight: self.smooth_weight,
        }
    }
}

/// The optimiser settings as flags, one per entry of the library's [`SETTINGS`] (its name, kind,
/// help and the default of [`OptimizerOptions::default`]): nothing about a setting is written
/// here.
#[derive(Debug, Clone)]
pub struct OptimizerArgs(pub OptimizerOptions, Vec<&'static Setting>);

impl OptimizerArgs {
    /// The optimiser configuration and the run plan these options describe, for genomes of
    /// `mapping`; a setting given on the command line that the chosen optimiser does not read
    /// is named in a warning (Python refuses it).
    pub fn config(&self, mapping: Mapping) -> anyhow::Result<(OptimizerConfig, RunPlan)> {
        let config = self.0.config(mapping)?;
        for s in self.1.iter().filter(|s| !s.used_by(config.kind())) {
            eprintln!(
                "warning: --{} is not read by --optimizer {} (ignored)",
                s.flag(),
                config.name()
            );
        }
        Ok((config, self.0.plan(mapping)?))
    }
}

impl clap::FromArgMatches for OptimizerArgs {
    fn from_arg_matches(m: &clap::ArgMatches) -> Result<Self, clap::Error> {
        let mut o = OptimizerOptions::default();
        let given = SETTINGS
            .iter()
            .filter(|s| m.value_source(s.name) == Some(clap::parser::ValueSource::CommandLine))
            .collect();
        for s in SETTINGS {
            let text = match s.kind {
                SettingKind::Flag => m.get_flag(s.name).then(|| "true".to_string()),
                _ => m.get_one::<String>(s.name).cloned(),
            };
            if let Some(text) = text {
                o.set(s.name, &text)
                    .map_err(|e| clap::Error::raw(clap::error::ErrorKind::ValueValidation, e))?;
            }
        }
        Ok(OptimizerArgs(o, given))
    }

    fn update_from_arg_matches(&mut self, m: &clap::ArgMatches) -> Result<(), clap::Error> {
        *self = Self::from_arg_matches(m)?;
        Ok(())
    }
}

impl Args for OptimizerArgs {
    fn augment_args(cmd: clap::Command) -> clap::Command {
        let defaults = OptimizerOptions::default();
        SETTINGS.iter().fold(cmd, |cmd, s| {
            let arg = clap::Arg::new(s.name)
                .long(s.flag())
                .help(s.doc)
                .value_name(s.name.to_uppercase());
            // Each value is read by the library's own `set`, so a bad one is refused here,
            // with clap's usage line, and never later.
            let name = s.name;
            let checked = move |text: &str| {
                let set = OptimizerOptions::default().set(name, text);
                set.map(|()| text.to_string()).map_err(|e| match e {
                    mocap_retarget::Error::Parameter { why, .. } => why,
                    other => other.to_string(),
                })
            };
            let arg = match s.kind {
                SettingKind::Flag => arg.action(clap::ArgAction::SetTrue),
                SettingKind::Optimizer => arg.value_parser(PossibleValuesParser::new(
                    OptimizerKind::ALL.iter().map(|k| k.name()),
                )),
                SettingKind::Number => arg.allow_negative_numbers(true).value_parser(checked),
                SettingKind::Range => arg.allow_hyphen_values(true).value_parser(checked),
                SettingKind::Count => arg.value_parser(checked),
            };
            let arg = match (s.kind, defaults.get(s.name)) {
                (SettingKind::Flag, _) | (_, None) => arg,
                (_, Some(d)) => arg.default_value(d),
            };
            cmd.arg(arg)
        })
    }

    fn augment_args_for_update(cmd: clap::Command) -> clap::Command {
        Self::augment_args(cmd)
    }
}

#[derive(Debug, Clone, Args)]
pub struct OptimizeArgs {
    #[command(flatten)]
    pub motion: MotionArgs,
    #[command(flatten)]
    pub features: FeatureArgs,
    #[command(flatten)]
    pub fitness: FitnessArgs,
    #[command(flatten)]
    pub optimizer: OptimizerArgs,
    /// What is optimised (§15): `linear`, a W that maps every frame the same way (it runs on
    /// new takes), or `free`, θ̂ of every frame itself: the best trajectory for this one take
    /// (L-BFGS on the exact gradient; about twice as close as W where W cannot follow).
    #[arg(long, value_parser = choice::<Mapping>(), default_value = "linear")]
    pub mapping: Mapping,
    /// --mapping free: start from this results folder's trajectory.csv (the same motion and
    /// robot) instead of the home pose in every frame.
    #[arg(long)]
    pub init_from: Option<PathBuf>,
    #[arg(long, value_parser = choice::<BackendKind>(), default_value = "auto")]
    pub backend: BackendKind,
    /// Results folder.
    #[arg(long)]
    pub out: PathBuf,
    /// No progress (the results table is still printed).
    #[arg(long)]
    pub quiet: bool,
    /// Nothing but errors.
    #[arg(long)]
    pub silent: bool,
    /// Play the best trajectory back in the physics simulation afterwards.
    #[arg(long)]
    pub playback: bool,
    /// Skip the plots and viewer.html at the end.
    #[arg(long)]
    pub no_report: bool,
    /// Write a checkpoint every N generations (0: never), so that an interrupted run continues
    /// with --resume (as experiments do, every 5 by default).
    #[arg(long, default_value_t = 5)]
    pub checkpoint_every: usize,
    /// Continue from the checkpoint of an interrupted run into this folder, if there is one
    /// (same results as an uninterrupted run); an existing folder is replaced at the end.
    #[arg(long, conflicts_with = "force")]
    pub resume: bool,
    /// Replace an existing results folder (without it, an existing --out is refused).
    #[arg(long)]
    pub force: bool,
}

#[derive(Debug, Clone, Args)]
pub struct CompareArgs {
    #[command(flatten)]
    pub motion: MotionArgs,
    #[command(flatten)]
    pub features: FeatureArgs,
    #[command(flatten)]
    pub fitness: FitnessArgs,
    /// Seeds per optimiser (0..runs).
    #[arg(long, default_value_t = 3)]
    pub runs: usize,
    /// Budget of CMA-ES and L-BFGS in evaluation-equivalents (the GA's thesis spend).
    #[arg(long, default_value_t = 8192)]
    pub evals: usize,
    #[arg(long, value_parser = choice::<BackendKind>(), default_value = "cpu")]
    pub backend: BackendKind,
    /// Output folder (compare.md, compare.json, fitness_time.svg).
    #[arg(long)]
    pub out: PathBuf,
    /// Replace an existing output folder.
    #[arg(long)]
    pub force: bool,
    /// No per-run lines.
    #[arg(long)]
    pub quiet: bool,
}

#[derive(Debug, Clone, Args)]
pub struct RetargetArgs {
    /// The new take, and how to read it.
    #[command(flatten)]
    pub motion: MotionArgs,
    /// The results folder (or its best.json) whose W to apply; its config.toml gives the marker
    /// set, robot, feature, fitness and §10 options.
    #[arg(long)]
    pub weights: PathBuf,
    /// Results folder for the retargeted take.
    #[arg(long)]
    pub out: PathBuf,
    /// Override the recorded marker set (must give the same number of virtual markers).
    #[arg(long)]
    pub markers: Option<String>,
    /// Override the recorded robot (must have the same number of joints).
    #[arg(long)]
    pub robot: Option<String>,
    /// Override the recorded time scale k of the §10 report.
    #[arg(long)]
    pub time_scale: Option<f64>,
    /// Override the recorded kinds counted in G (pos, vel, acc, floor, coll, or all).
    #[arg(long)]
    pub constraints: Option<String>,
    /// Override the recorded mounting-plane height, m.
    #[arg(long, allow_negative_numbers = true, conflicts_with = "no_floor")]
    pub floor: Option<f64>,
    /// No floor check.
    #[arg(long)]
    pub no_floor: bool,
    #[command(flatten)]
    pub retime: RetimeArgs,
    /// Skip the plots and viewer.html.
    #[arg(long)]
    pub no_report: bool,
    /// Replace an existing --out folder.
    #[arg(long)]
    pub force: bool,
    /// Print the result as JSON.
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Clone, Args)]
pub struct ExportTrajectoryArgs {
    /// A results folder (optimize or retarget) or a trajectory.csv.
    pub input: PathBuf,
    /// Output format.
    #[arg(long, value_parser = choice::<ExportFormat>())]
    pub format: ExportFormat,
    /// Samples per second (default: the motion's fps; UR controllers: 125 for CB3, 500 for
    /// e-Series).
    #[arg(long)]
    pub rate: Option<f64>,
    /// The older spelling of `--retime uniform:K|uniform:auto`.
    #[arg(long, conflicts_with = "retime")]
    pub time_scale: Option<String>,
    #[command(flatten)]
    pub retime: RetimeArgs,
    /// ROS 2: the first point's time, s (the controller moves from wherever the arm is to the
    /// first sample meanwhile).
    /// [default: 3, or longer when the arm needs longer from its home pose to the first point
    /// at its limits; at least 0.5].
    #[arg(long)]
    pub lead_in: Option<f64>,
    /// URScript: servoj's lookahead time, s, in [0.03, 0.2] (longer: smoother, more lag).
    #[arg(long, default_value_t = mocap_retarget::export::Servo::default().lookahead_s)]
    pub lookahead: f64,
    /// URScript: servoj's proportional gain, in [100, 2000] (higher: tighter, less damped).
    #[arg(long, default_value_t = mocap_retarget::export::Servo::default().gain)]
    pub gain: f64,
    /// Output file; `-` writes to standard output.
    #[arg(long)]
    pub out: PathBuf,
    /// Robot for a bare trajectory.csv (default: the results' robot, else ur5).
    #[arg(long)]
    pub robot: Option<String>,
    /// Export even when the §14 checks on the samples fail (position, floor, self-collision,
    /// velocity, acceleration, jerk), or URScript for a robot that is not a UR arm.
    #[arg(long)]
    pub force: bool,
}

/// §14: how the robot's time follows the performer's.
#[derive(Debug, Clone, Args)]
pub struct RetimeArgs {
    /// `follow` (time-optimal within vmax/amax, never ahead of the performer, at rest at both
    /// ends; the default), `uniform:K` (K ≥ 1 times slower), `uniform:auto` (the smallest
    /// such K within the limits) or `none` (the performer's timing).
    #[arg(long)]
    pub retime: Option<String>,
    /// The fraction of vmax and amax the retiming and the checks use, in (0, 1].
    #[arg(long, default_value_t = 1.0)]
    pub margin: f64,
}

impl RetimeArgs {
    /// The mode (`follow` when not given).
    pub fn mode(&self) -> anyhow::Result<mocap_retarget::export::Retime> {
        Ok(match &self.retime {
            Some(t) => mocap_retarget::export::Retime::parse(t)?,
            None => mocap_retarget::export::Retime::Follow,
        })
    }
}

#[derive(Debug, Clone, Args)]
pub struct PlaybackArgs {
    /// A results folder (from `optimize`) or a trajectory.csv.
    pub input: PathBuf,
    /// Motion to recompute the §6 metrics against (default: the one in config.toml).
    #[arg(long)]
    pub motion: Option<PathBuf>,
    /// Robot for a bare trajectory.csv (default: the results' robot, else ur5).
    #[arg(long)]
    pub robot: Option<String>,
    /// Physics steps per motion frame.
    #[arg(long, default_value_t = 4)]
    pub substeps: usize,
    /// The targets' rate, Hz: play the samples a controller at this rate receives (125 for
    /// UR CB3, 500 for e-Series), as `export-trajectory --rate` writes them (default: the
    /// motion's fps, §9).
    #[arg(long)]
    pub rate: Option<f64>,
    #[command(flatten)]
    pub retime: RetimeArgs,
    /// Switch off the model-based gravity compensation.
    #[arg(long)]
    pub no_gravity_comp: bool,
    /// Print the report as JSON.
    #[arg(long)]
    pub json: bool,
    /// Where playback.csv and playback.json go (default: beside the trajectory).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// The folder named in messages when the files are written into a staging folder that is
    /// published later (set by `optimize --playback`, not a command-line option).
    #[arg(skip)]
    pub published_as: Option<PathBuf>,
    /// No text report (set by `optimize --silent --playback`).
    #[arg(skip)]
    pub silent: bool,
}

#[derive(Debug, Clone, Args)]
pub struct LiveArgs {
    /// The results folder (or its best.json) whose W runs live.
    #[arg(long, value_name = "RESULTS_DIR")]
    pub weights: PathBuf,
    /// `replay:FILE[@SPEED]`, `qtm:HOST[:PORT]` (default port 22223) or `osc:PORT`.
    #[arg(long)]
    pub source: String,
    /// `rtde:HOST[:PORT][/SCRIPT_PORT]`, `osc:HOST:PORT`, `csv:FILE` or (built with
    /// `--features ros2`) `ros2:TOPIC`; repeat for several.
    #[arg(long, required = true)]
    pub sink: Vec<String>,
    /// Control cycles (commands) per second (UR e-Series: 500, CB3: 125).
    #[arg(long, default_value_t = 500.0)]
    pub rate: f64,
    /// The limiter keeps velocity, acceleration and jerk within this fraction of the limits
    /// (start slow on a real arm: 0.25).
    #[arg(long, default_value_t = 1.0)]
    pub margin: f64,
    /// servoj's lookahead time, s (RTDE sink; UR allows 0.03–0.2).
    #[arg(long, default_value_t = 0.1)]
    pub lookahead: f64,
    /// servoj's gain (RTDE sink; UR allows 100–2000).
    #[arg(long, default_value_t = 300.0)]
    pub gain: f64,
    /// A robot (preset or file) with the same joints instead of the recorded one (e.g. one
    /// that gives amax and jmax).
    #[arg(long)]
    pub robot: Option<String>,
    /// End after this many seconds.
    #[arg(long)]
    pub duration: Option<f64>,
    /// Write the latency and event report here (JSON).
    #[arg(long, value_name = "FILE.json")]
    pub report: Option<PathBuf>,
    /// No line per second.
    #[arg(long)]
    pub quiet: bool,
}

#[derive(Debug, Clone, Args)]
pub struct FakeQtmArgs {
    /// The take to stream.
    pub motion: PathBuf,
    #[arg(long, default_value = "127.0.0.1")]
    pub host: String,
    #[arg(long, default_value_t = 22223)]
    pub port: u16,
    /// The take's rate × this.
    #[arg(long, default_value_t = 1.0)]
    pub speed: f64,
    /// Drop the connection once after this many frames (to try a reconnect).
    #[arg(long)]
    pub drop_after: Option<u64>,
}

#[derive(Debug, Clone, Args)]
pub struct FakeRtdeArgs {
    /// The robot whose limits every command is checked against: a results folder (its robot
    /// and floor) or a robot preset or file.
    #[arg(long)]
    pub robot: String,
    #[arg(long, default_value = "127.0.0.1")]
    pub host: String,
    #[arg(long, default_value_t = 30004)]
    pub port: u16,
    #[arg(long, default_value_t = 30002)]
    pub script_port: u16,
    /// The controller's cycle, Hz.
    #[arg(long, default_value_t = 500.0)]
    pub rate: f64,
    /// Close the first connection after this many commands (to try a sink disconnect).
    #[arg(long)]
    pub drop_after: Option<usize>,
    /// On the first connection, report the servo program stopped after this many commands
    /// (as its watchdog or the pendant's stop would).
    #[arg(long)]
    pub stop_program_after: Option<usize>,
    /// End after this many connections have ended.
    #[arg(long, default_value_t = 1)]
    pub sessions: usize,
    /// Write what was received and judged here (JSON).
    #[arg(long, value_name = "FILE.json")]
    pub report: Option<PathBuf>,
}

#[derive(Debug, Clone, Args)]
pub struct BenchArgs {
    /// Comma-separated backends to time.
    #[arg(long, default_value = "cpu-ref,cpu,gpu")]
    pub backends: String,
    /// Robots to time, comma-separated (presets or files); with several, a table of each
    /// one's throughput relative to the first.
    #[arg(long, default_value = "ur5")]
    pub robots: String,
    #[arg(long, default_value_t = 300)]
    pub pop: usize,
    /// Frames of the synthetic motion (ignored with --motion).
    #[arg(long, default_value_t = 3990)]
    pub frames: usize,
    /// A real motion instead of a synthetic one.
    #[arg(long)]
    pub motion: Option<PathBuf>,
    #[arg(long, default_value = "full28")]
    pub markers: String,
    #[arg(long, value_parser = choice::<FitnessKind>(), default_value = "ejdm")]
    pub fitness: FitnessKind,
    #[arg(long, value_parser = choice::<VelocityMode>(), default_value = "weighted")]
    pub velocity: VelocityMode,
    /// Timed repetitions per backend (after one warm-up).
    #[arg(long, default_value_t = 5)]
    pub reps: usize,
    /// Instead of the backends: time §14's retiming of this results folder's (or
    /// trajectory.csv's) trajectory — TOPP-RA alone, the second-order `follow` and the
    /// jerk-limited one, each with its samples and checks at --rate.
    #[arg(long, value_name = "RESULTS_DIR|trajectory.csv")]
    pub retime: Option<PathBuf>,
    /// Instead of the backends: the live path's (§17) per-frame cost of mapping + limiter on
    /// this results folder, over the take it was optimised on (or --motion), at --rate.
    #[arg(long, value_name = "RESULTS_DIR")]
    pub live: Option<PathBuf>,
    /// With --live: also run this many seconds in real time through the QTM and RTDE test
    /// doubles over loopback and print the latency (0: skip).
    #[arg(long, default_value_t = 10.0)]
    pub live_seconds: f64,
    /// Samples per second of the timed retiming (--retime) or control cycles (--live).
    #[arg(long, default_value_t = 500.0)]
    pub rate: f64,
    /// Skip cpu-ref repetitions beyond this many individual-frames (it is slow); it is then
    /// timed on a subset of the population and scaled.
    #[arg(long, default_value_t = 20_000_000)]
    pub ref_budget: usize,
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Clone, Args)]
#[command(args_conflicts_with_subcommands = true, subcommand_negates_reqs = true)]
pub struct ExperimentCmd {
    #[command(subcommand)]
    pub sub: Option<ExperimentSub>,
    #[command(flatten)]
    pub run: ExperimentArgs,
}

#[derive(Debug, Clone, Subcommand)]
pub enum ExperimentSub {
    /// Combine the folders of several shards into one set of tables.
    Merge {
        /// Shard output folders.
        #[arg(required = true)]
        dirs: Vec<PathBuf>,
        /// Merged output folder.
        #[arg(long)]
        out: PathBuf,
        /// Merge even when some job of the manifest has no finished result (a failed shard).
        #[arg(long)]
        allow_partial: bool,
    },
}

#[derive(Debug, Clone, Args)]
pub struct ExperimentArgs {
    /// The experiment manifest (TOML); with `--preset tradeoff`, the motion file.
    pub manifest: Option<PathBuf>,
    /// A built-in manifest instead: `thesis` (the thesis' grids on the HDM05 takes), or
    /// `tradeoff MOTION` (§16's trade-off on one take: μ = 0, 1, 5 × all five constraints or
    /// geometry-only × the performer 0.5 m up or placed by --place auto from there; arm4
    /// Euclidean, affine W, strict at k = 1.15, one L-BFGS run each).
    #[arg(long)]
    pub preset: Option<String>,
    /// Folder with the HDM05 C3D files for `--preset thesis`.
    #[arg(long)]
    pub data: Option<PathBuf>,
    /// Output folder.
    #[arg(long, required = true)]
    pub out: Option<PathBuf>,
    /// Continue interrupted jobs from their checkpoints (finished jobs are always kept).
    #[arg(long)]
    pub resume: bool,
    /// Run only slice I of N of the job list (`I/N`, 1-based).
    #[arg(long)]
    pub shard: Option<String>,
    /// Override the manifest's backend.
    #[arg(long, value_parser = choice::<BackendKind>())]
    pub backend: Option<BackendKind>,
    /// Override the manifest's GA population size.
    #[arg(long)]
    pub pop: Option<usize>,
    /// Override the manifest's generation count.
    #[arg(long)]
    pub gens: Option<usize>,
    /// Override the manifest's number of runs (GA and CMA-ES).
    #[arg(long)]
    pub runs: Option<usize>,
    /// No progress bars.
    #[arg(long)]
    pub quiet: bool,
}

/// The library's validated run specification from the motion, feature and fitness options.
pub fn run_spec(
    m: &MotionArgs,
    f: &FeatureArgs,
    fit: &FitnessArgs,
    (optimizer, plan): (OptimizerConfig, RunPlan),
    backend: BackendKind,
    checkpoint_every: usize,
) -> anyhow::Result<RunSpec> {
    let spec = RunSpec {
        motion: m.file.clone(),
        load: m.load_options()?,
        markers: f.markers.clone(),
        robot: fit.robot.clone(),
        robot_options: fit.robot_options(),
        problem: ProblemSpec {
            features: f.options(),
            fitness: fit.params(),
            feasibility: fit.feasibility.params()?,
            ranking: fit.feasibility.ranking()?,
            mapping: Mapping::Linear,
            place: f.place,
        },
        optimizer,
        plan,
        backend,
        checkpoint_every,
        init_from: None,
    };
    spec.validate()?;
    Ok(spec)
}

impl TryFrom<&OptimizeArgs> for RunSpec {
    type Error = anyhow::Error;

    fn try_from(a: &OptimizeArgs) -> anyhow::Result<RunSpec> {
        let mut spec = RunSpec {
            init_from: a.init_from.clone(),
            ..run_spec(
                &a.motion,
                &a.features,
                &a.fitness,
                a.optimizer.config(a.mapping)?,
                a.backend,
                a.checkpoint_every,
            )?
        };
        spec.problem.mapping = a.mapping;
        spec.validate()?;
        Ok(spec)
    }
}
