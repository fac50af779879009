//! WGSL for the GPU evaluator: the static reduction shader, the four per-problem frames kernels
//! generated from their templates in `shaders/` (`fitness.wgsl`, `violations.wgsl`,
//! `fitness_gradient.wgsl`, `violations_gradient.wgsl`, which include `frames_common.wgsl` and
//! the violations' `segment.wgsl`), and the `#[repr(C)]` mirrors of their uniform structs.
//!
//! Each template is the kernel's WGSL: its header (what it computes, what its bindings hold),
//! its entry point and every part that does not depend on the problem. The generator fills the
//! slots (a line that is exactly `//#NAME`) with what does: the sizes, and the robot's kinematic
//! model (`robot::kinematics`, z form) baked into unrolled forward kinematics (terms that are
//! zero or ±1 are folded away here, since a shader compiler may not fold `0.0 * x`), the
//! fitness weights and the pairs, unrolled over joints and individuals, so the kernel has no
//! loop over joints or individuals, only over angle columns and markers. It works for any joint
//! count.

use std::fmt::Write;

use bytemuck::{Pod, Zeroable};

use crate::fitness::{JlMode, Mapping, Problem, TermWeights, VelocityMode};
use crate::mocap::features::AngleMode;

/// One kernel's template in `shaders/`: WGSL in which a line `//#include FILE` stands for one
/// of [`INCLUDES`] and any other line `//#NAME` is a slot its generator fills.
#[derive(Debug, Clone, Copy)]
pub struct Template {
    /// Its file name in `shaders/`.
    pub file: &'static str,
    /// Its text.
    pub text: &'static str,
}

impl Template {
    /// The names of its slots, in the order of the text.
    pub fn slots(&self) -> Vec<&'static str> {
        self.text
            .lines()
            .filter_map(|l| l.trim_end().strip_prefix("//#"))
            .filter(|name| !name.starts_with("include "))
            .collect()
    }
}

/// The [`Template`] of `shaders/FILE`.
macro_rules! template {
    ($file:literal) => {
        Template {
            file: $file,
            text: include_str!(concat!("../../../shaders/", $file)),
        }
    };
}

/// The fitness kernel f (§6), [`frames_kernel`].
pub const FITNESS: Template = template!("fitness.wgsl");
/// The violations kernel G (§10), [`violations_kernel`].
pub const VIOLATIONS: Template = template!("violations.wgsl");
/// The fitness gradient kernel ∇f (§13), [`gradient_kernel`].
pub const FITNESS_GRADIENT: Template = template!("fitness_gradient.wgsl");
/// The violations' gradient kernel ∇G (§13), [`violation_gradient_kernel`].
pub const VIOLATIONS_GRADIENT: Template = template!("violations_gradient.wgsl");
/// Every kernel template.
pub const TEMPLATES: [Template; 4] = [FITNESS, VIOLATIONS, FITNESS_GRADIENT, VIOLATIONS_GRADIENT];

/// What the frames kernels share (bindings, `sincos`, `locate`, `sum_frames`); not a kernel.
pub const FRAMES_COMMON_WGSL: &str = include_str!("../../../shaders/frames_common.wgsl");
/// The segment distance of the self-collision check (§10), included by the violations kernels.
pub const SEGMENT_WGSL: &str = include_str!("../../../shaders/segment.wgsl");
/// The files a template may include with a line `//#include FILE`, by file name.
pub const INCLUDES: [(&str, &str); 2] = [
    ("frames_common.wgsl", FRAMES_COMMON_WGSL),
    ("segment.wgsl", SEGMENT_WGSL),
];
/// The per-individual reduction over blocks (see its header for bindings).
pub const REDUCE_WGSL: &str = include_str!("../../../shaders/reduce.wgsl");
/// Invocations per workgroup of `reduce.wgsl`.
pub const REDUCE_WORKGROUP: u32 = 256;

/// Mirror of `Params` in `frames_common.wgsl`: one dispatch of a frames kernel.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Pod, Zeroable)]
pub struct FrameParams {
    /// First individual group (of K) of the dispatch, batch-local.
    pub ind_base: u32,
    /// Global index of the dispatch's first block of frames.
    pub block_base: u32,
    /// Global frame index of the bound segment's first stored frame.
    pub seg_base: u32,
    /// Frames stored in the bound segment.
    pub seg_len: u32,
}

/// Mirror of `Params` in `reduce.wgsl`: one dispatch of the reduction.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Pod, Zeroable)]
pub struct ReduceParams {
    /// First individual of the dispatch, batch-local.
    pub ind_base: u32,
    /// Blocks per individual.
    pub blocks: u32,
    pub _pad0: u32,
    pub _pad1: u32,
}

/// The shape choices of one frames kernel.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct KernelConfig {
    /// Frames per workgroup, a power of two ≥ 2.
    pub workgroup_frames: u32,
    /// Individuals per invocation K (≥ 1): each loaded frame of motion data serves K genomes.
    pub individuals: u32,
    /// Whether W is staged in workgroup memory (else read from the genome buffer directly,
    /// for genomes too large for the device's workgroup storage).
    pub w_in_workgroup: bool,
}

impl KernelConfig {
    /// Bytes of workgroup memory the kernel declares.
    pub fn workgroup_bytes(&self, problem: &Problem) -> u64 {
        let k = self.individuals as u64;
        let red = k * self.workgroup_frames as u64;
        let w = if self.w_in_workgroup {
            k * problem.genes() as u64 + k * separate_wv(problem) as u64
        } else {
            0
        };
        4 * (red + w)
    }
}

/// The fitness terms a kernel sums (§6): the weights of D, λ·V and E, and which are used (E
/// only with pairs).
struct Terms {
    wd: f64,
    wvl: f64,
    we: f64,
    use_d: bool,
    use_v: bool,
    use_e: bool,
}

fn terms(problem: &Problem) -> Terms {
    let TermWeights { d, v, e } = problem.params.kind.weights();
    Terms {
        wd: d,
        wvl: v * problem.params.velocity_weight,
        we: e,
        use_d: d != 0.0,
        use_v: v != 0.0,
        use_e: e != 0.0 && !problem.features.pairs.is_empty(),
    }
}

/// Whether V is the weighted variant and is used at all.
fn weighted_v(problem: &Problem) -> bool {
    problem.params.kind.weights().uses_velocity()
        && problem.params.velocity == VelocityMode::Weighted
}

/// Floats of a separate W' array per individual (xyz angles with weighted V), else 0.
fn separate_wv(problem: &Problem) -> usize {
    if weighted_v(problem) && problem.features.angle_mode == AngleMode::Xyz {
        problem.dof() * problem.markers()
    } else {
        0
    }
}

/// Joint 1's origin p_0 and axis z_1 as WGSL constants (fixed: C_1 of the kinematic model).
fn first_joint(problem: &Problem) -> (String, String) {
    let c = &problem.kinematics.links[0].origin;
    let v = |col: usize| {
        format!(
            "vec3<f32>({}, {}, {})",
            lit(snap(c[0][col])),
            lit(snap(c[1][col])),
            lit(snap(c[2][col]))
        )
    };
    (v(3), v(2))
}

/// A WGSL f32 literal.
fn lit(x: f64) -> String {
    let v = x as f32;
    let s = format!("{v:?}");
    if s.contains('.') || s.contains('e') || s.contains("inf") || s.contains("NaN") {
        s
    } else {
        format!("{s}.0")
    }
}

/// Snaps values within 1e-12 of 0 or ±1 to them (cos(π/2) is 6e-17 in f64), so that the
/// generator can drop the term.
fn snap(x: f64) -> f64 {
    for v in [0.0, 1.0, -1.0] {
        if (x - v).abs() < 1e-12 {
            return v;
        }
    }
    x
}

/// A sum of terms coef · product-of-variables, for the symbolic forward kinematics.
#[derive(Debug, Clone, Default)]
struct Sym(Vec<(f64, Vec<String>)>);

impl Sym {
    fn constant(c: f64) -> Sym {
        if c == 0.0 {
            Sym::default()
        } else {
            Sym(vec![(c, vec![])])
        }
    }
    fn var(c: f64, name: &str) -> Sym {
        if c == 0.0 {
            Sym::default()
        } else {
            Sym(vec![(c, vec![name.to_string()])])
        }
    }
    fn mul(&self, o: &Sym) -> Sym {
        let mut out = Vec::new();
        for (ca, va) in &self.0 {
            for (cb, vb) in &o.0 {
                let mut v = va.clone();
                v.extend(vb.iter().cloned());
                out.push((ca * cb, v));
            }
        }
        Sym(out)
    }
    fn add(mut self, o: Sym) -> Sym {
        self.0.extend(o.0);
        self
    }
    fn expr(&self) -> String {
        if self.0.is_empty() {
            return "0.0".into();
        }
        let mut s = String::new();
        for (i, (c, v)) in self.0.iter().enumerate() {
            let neg = *c < 0.0;
            let mag = c.abs();
            if i == 0 {
                if neg {
                    s.push('-');
                }
            } else {
                s.push_str(if neg { " - " } else { " + " });
            }
            let factors: Vec<String> = if v.is_empty() || mag != 1.0 {
                std::iter::once(lit(mag)).chain(v.iter().cloned()).collect()
            } else {
                v.clone()
            };
            s.push_str(&factors.join(" * "));
        }
        s
    }
    /// Binds the value to `name` unless it is a constant or a plain variable.
    fn materialise(self, name: &str, code: &mut String) -> Sym {
        let simple = self.0.len() == 1 && self.0[0].1.len() <= 1 && {
            let (c, v) = &self.0[0];
            v.is_empty() || *c == 1.0
        };
        if self.0.is_empty() || simple {
            return self;
        }
        let _ = writeln!(code, "    let {name} = {};", self.expr());
        Sym::var(1.0, name)
    }
}

/// What [`fk_function`] returns after p_1 … p_M.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum FkExtra {
    /// Nothing more.
    None,
    /// c_1 … c_M, the corners of the capsule legs (§10).
    Corners,
    /// z_1 … z_{M−1}, the axes of joints 2 … M in the base frame (§13's adjoint).
    Axes,
    /// Both: c_1 … c_M, then z_1 … z_{M−1} (the violations' gradient).
    CornersAxes,
}

/// `fn fk(x0: f32, …) -> array<vec3<f32>, …>`: joint limits (EJDM-JL), then the chain in the
/// z form of `robot::kinematics` — T = C_1, then per joint T ← T · Motion_z(x_m) · C_{m+1}
/// (a rotation about z, or a translation along z for a prismatic joint) — returning p_1 … p_M
/// (§6, §12), then what `extra` asks for.
fn fk_function(problem: &Problem, extra: FkExtra) -> String {
    let joints = &problem.robot.joints;
    let kin = &problem.kinematics;
    let m_count = joints.len();
    let args: Vec<String> = (0..m_count).map(|m| format!("x{m}: f32")).collect();
    let outputs = match extra {
        FkExtra::None => m_count,
        FkExtra::Corners => 2 * m_count,
        FkExtra::Axes => 2 * m_count - 1,
        FkExtra::CornersAxes => 3 * m_count - 1,
    };
    let mut code = format!(
        "fn fk({}) -> array<vec3<f32>, {outputs}> {{\n",
        args.join(", ")
    );
    // With `Corners`: also c_i = o_i + leg_i z_i, the corner of link i's capsule legs (§10).
    let mut corner_outs = Vec::new();
    let mut axis_outs = Vec::new();
    let p = &problem.params;
    let first = &kin.links[0].origin;
    let mut r: [[Sym; 3]; 3] = Default::default();
    let mut pos: [Sym; 3] = Default::default();
    for i in 0..3 {
        for k in 0..3 {
            r[i][k] = Sym::constant(snap(first[i][k]));
        }
        pos[i] = Sym::constant(snap(first[i][3]));
    }
    let mut outs = Vec::new();
    let vec3 = |v: &[Sym; 3]| {
        format!(
            "vec3<f32>({}, {}, {})",
            v[0].expr(),
            v[1].expr(),
            v[2].expr()
        )
    };
    for (m, (j, link)) in joints.iter().zip(&kin.links).enumerate() {
        let mut coordinate = format!("x{m}");
        if p.kind.limited() {
            let (lo, hi) = (lit(j.jl_range().0), lit(j.jl_range().1));
            let limited = match p.jl_mode {
                JlMode::Scale => format!("{} * x{m}", lit(p.jl_gamma)),
                JlMode::Clamp => format!("clamp(x{m}, {lo}, {hi})"),
            };
            let _ = writeln!(
                code,
                "    let y{m} = select(x{m}, {limited}, x{m} >= {hi} || x{m} < {lo});"
            );
            coordinate = format!("y{m}");
        }
        if matches!(extra, FkExtra::Corners | FkExtra::CornersAxes) {
            let leg = Sym::constant(snap(link.leg));
            let c: [Sym; 3] = std::array::from_fn(|i| pos[i].clone().add(r[i][2].mul(&leg)));
            corner_outs.push(vec3(&c));
        }
        if link.prismatic {
            // T ← T · Tz(q): p += q · R e_z.
            let q = Sym::var(1.0, &coordinate);
            for (i, pi) in pos.iter_mut().enumerate() {
                *pi = pi
                    .clone()
                    .add(r[i][2].mul(&q))
                    .materialise(&format!("t{m}_{i}"), &mut code);
            }
        } else {
            let _ = writeln!(code, "    let cs{m} = sincos({coordinate});");
            let _ = writeln!(code, "    let s{m} = cs{m}.x;\n    let c{m} = cs{m}.y;");
            let (s, c) = (
                Sym::var(1.0, &format!("s{m}")),
                Sym::var(1.0, &format!("c{m}")),
            );
            let neg_s = Sym::var(-1.0, &format!("s{m}"));
            // T ← T · Rz(q): columns 0 and 1 turn.
            for (i, row) in r.iter_mut().enumerate() {
                let c0 = row[0].mul(&c).add(row[1].mul(&s));
                let c1 = row[1].mul(&c).add(row[0].mul(&neg_s));
                row[0] = c0.materialise(&format!("q{m}_{i}0"), &mut code);
                row[1] = c1.materialise(&format!("q{m}_{i}1"), &mut code);
            }
        }
        // T ← T · C_{m+1} (the tool frame after the last joint, whose rotation is unused).
        let cm = kin.links.get(m + 1).map_or(&kin.tip, |l| &l.origin);
        let mut new_pos: [Sym; 3] = Default::default();
        for (i, np) in new_pos.iter_mut().enumerate() {
            let mut acc = pos[i].clone();
            for k in 0..3 {
                acc = acc.add(r[i][k].mul(&Sym::constant(snap(cm[k][3]))));
            }
            *np = acc.materialise(&format!("p{m}_{i}"), &mut code);
        }
        let mut new_r: [[Sym; 3]; 3] = Default::default();
        if m + 1 < m_count {
            for (i, row) in new_r.iter_mut().enumerate() {
                for (col, e) in row.iter_mut().enumerate() {
                    let mut acc = Sym::default();
                    for k in 0..3 {
                        acc = acc.add(r[i][k].mul(&Sym::constant(snap(cm[k][col]))));
                    }
                    *e = acc.materialise(&format!("r{m}_{i}{col}"), &mut code);
                }
            }
        }
        r = new_r;
        pos = new_pos;
        if matches!(extra, FkExtra::Axes | FkExtra::CornersAxes) && m + 1 < m_count {
            axis_outs.push(vec3(&[r[0][2].clone(), r[1][2].clone(), r[2][2].clone()]));
        }
        outs.push(vec3(&pos));
    }
    outs.extend(corner_outs);
    outs.extend(axis_outs);
    let _ = writeln!(
        code,
        "    return array<vec3<f32>, {outputs}>(\n        {}\n    );\n}}",
        outs.join(",\n        ")
    );
    code
}

/// The fitness kernel for `problem` (`shaders/fitness.wgsl` filled), ready for
/// `create_shader_module`.
pub fn frames_kernel(problem: &Problem, cfg: &KernelConfig) -> String {
    assert!(
        cfg.workgroup_frames >= 2 && cfg.workgroup_frames.is_power_of_two(),
        "workgroup_frames must be a power of two ≥ 2"
    );
    assert!(cfg.individuals >= 1, "individuals must be ≥ 1");
    let (m_count, cols) = (problem.dof(), problem.columns());
    let l_genes = problem.genes();
    let k_count = cfg.individuals as usize;
    let wg = cfg.workgroup_frames as usize;
    let params = &problem.params;
    let Terms {
        wd,
        wvl,
        we,
        use_d,
        use_v,
        use_e,
    } = terms(problem);
    let kinematic = use_v && params.velocity == VelocityMode::Kinematic;
    let weighted = use_v && !kinematic;
    let wv_len = separate_wv(problem);

    let (constants, workgroup, load) = preamble(problem, cfg, wv_len);
    // Expressions for W_k[idx] and W'_k[m][j] (idx and j are WGSL expressions).
    let w_at = |k: usize, idx: &str| w_expr(cfg, l_genes, k, idx);
    let wv_at = |k: usize, m: usize, j: &str| wv_expr(problem, cfg, k, m, j);

    let mut body = String::new();
    let b = &mut body;
    let km = || (0..k_count).flat_map(|k| (0..m_count).map(move |m| (k, m)));
    // θ̂ = W θ at t (and at the gradient's neighbours lo, hi for kinematic V).
    let at_sets: &[&str] = if kinematic { &["", "lo", "hi"] } else { &[""] };
    if kinematic {
        let _ = writeln!(
            b,
            "    // numpy.gradient: central differences, one-sided at the ends.\n    \
             let tlo = select(tc - 1u, 0u, tc == 0u);\n    let thi = select(tc + 1u, T - 1u, tc == T - 1u);\n    \
             let hs = FPS / f32(thi - tlo);\n    let llo = tlo - params.seg_base;\n    let lhi = thi - params.seg_base;"
        );
    }
    if problem.mapping == Mapping::Free {
        // §15: θ̂ itself, frame-major in the genome (global frame indices).
        for set in at_sets {
            let frame = if set.is_empty() {
                "tc".to_string()
            } else {
                format!("t{set}")
            };
            for (k, m) in km() {
                let a = w_at(k, &format!("{frame} * M + {m}u"));
                let _ = writeln!(b, "    let a{set}{k}_{m} = {a};");
            }
        }
    } else {
        for set in at_sets {
            for (k, m) in km() {
                let _ = writeln!(b, "    var a{set}{k}_{m} = 0.0;");
            }
        }
        let _ = writeln!(b, "    for (var c = 0u; c < COLS; c++) {{");
        for set in at_sets {
            let idx = if set.is_empty() {
                "lt".to_string()
            } else {
                format!("l{set}")
            };
            let _ = writeln!(b, "        let th{set} = theta[c * sl + {idx}];");
        }
        for (k, m) in km() {
            let _ = writeln!(
                b,
                "        let w{k}_{m} = {};",
                w_at(k, &format!("{}u + c", m * cols))
            );
            for set in at_sets {
                let _ = writeln!(b, "        a{set}{k}_{m} += w{k}_{m} * th{set};");
            }
        }
        let _ = writeln!(b, "    }}");
    }
    let call = |set: &str, k: usize| {
        let a: Vec<String> = (0..m_count).map(|m| format!("a{set}{k}_{m}")).collect();
        format!("fk({})", a.join(", "))
    };
    for k in 0..k_count {
        let _ = writeln!(b, "    let p{k} = {};", call("", k));
    }
    if kinematic {
        for k in 0..k_count {
            let _ = writeln!(b, "    let plo{k} = {};", call("lo", k));
            let _ = writeln!(b, "    let phi{k} = {};", call("hi", k));
            for m in 0..m_count {
                let _ = writeln!(b, "    let u{k}_{m} = (phi{k}[{m}] - plo{k}[{m}]) * hs;");
            }
        }
    }
    if weighted {
        for (k, m) in km() {
            let _ = writeln!(b, "    var u{k}_{m} = vec3<f32>(0.0);");
        }
        let _ = writeln!(
            b,
            "    for (var j = 0u; j < N; j++) {{\n        let y = qd[j * sl + lt].xyz;"
        );
        for (k, m) in km() {
            let _ = writeln!(b, "        u{k}_{m} += {} * y;", wv_at(k, m, "j"));
        }
        let _ = writeln!(b, "    }}");
    }
    for k in 0..k_count {
        let _ = writeln!(
            b,
            "    var d{k} = 0.0;\n    var v{k} = 0.0;\n    var e{k} = 0.0;"
        );
    }
    if use_d || use_v {
        let _ = writeln!(b, "    for (var j = 0u; j < N; j++) {{");
        if use_d {
            let _ = writeln!(b, "        let x = q[j * sl + lt].xyz;");
        }
        if use_v {
            let _ = writeln!(b, "        let y = qd[j * sl + lt].xyz;");
        }
        for (k, m) in km() {
            if use_d {
                let _ = writeln!(
                    b,
                    "        let dp{k}_{m} = p{k}[{m}] - x;\n        d{k} += sqrt(dot(dp{k}_{m}, dp{k}_{m}));"
                );
            }
            if use_v {
                let _ = writeln!(
                    b,
                    "        let dv{k}_{m} = u{k}_{m} - y;\n        v{k} += sqrt(dot(dv{k}_{m}, dv{k}_{m}));"
                );
            }
        }
        let _ = writeln!(b, "    }}");
    }
    if use_e {
        for (i, &(m, j)) in problem.features.pairs.iter().enumerate() {
            let _ = writeln!(b, "    let z{i} = q[{j}u * sl + lt].xyz;");
            for k in 0..k_count {
                let _ = writeln!(
                    b,
                    "    let de{k}_{i} = p{k}[{m}] - z{i};\n    e{k} += sqrt(dot(de{k}_{i}, de{k}_{i}));"
                );
            }
        }
    }
    for k in 0..k_count {
        let mut terms = Vec::new();
        if use_d {
            terms.push(format!("{} * d{k}", lit(wd)));
        }
        if use_v {
            terms.push(format!("{} * v{k}", lit(wvl)));
        }
        if use_e {
            terms.push(format!("{} * e{k}", lit(we)));
        }
        if terms.is_empty() {
            terms.push("0.0".into());
        }
        let _ = writeln!(
            b,
            "    red[{}u + l] = select(0.0, {}, t < T);",
            k * wg,
            terms.join(" + ")
        );
    }

    fill(
        &FITNESS,
        &[
            ("CONSTANTS", &constants),
            ("WORKGROUP", &workgroup),
            ("FK", &fk_function(problem, FkExtra::None)),
            ("LOAD_W", &load),
            ("BODY", &body),
        ],
    )
}

/// `template` with its includes and its slots filled by `parts` (slot name, text), given in the
/// template's order. Every slot of the template must be given, and only those: a generator
/// that gives another is a bug, caught here and by tests/shaders.rs.
fn fill(template: &Template, parts: &[(&str, &str)]) -> String {
    let given: Vec<&str> = parts.iter().map(|(name, _)| *name).collect();
    assert_eq!(given, template.slots(), "the parts of {}", template.file);
    let extra: usize = parts.iter().map(|(_, text)| text.len()).sum();
    let mut out = String::with_capacity(template.text.len() + FRAMES_COMMON_WGSL.len() + extra);
    for line in template.text.lines() {
        let line = line.trim_end();
        if let Some(file) = line.strip_prefix("//#include ") {
            let (_, text) = INCLUDES
                .iter()
                .find(|(name, _)| *name == file)
                .unwrap_or_else(|| panic!("{}: no shader {file} to include", template.file));
            out.push_str(text.trim_end_matches('\n'));
        } else if let Some((_, text)) = line
            .strip_prefix("//#")
            .and_then(|name| parts.iter().find(|(n, _)| *n == name))
        {
            out.push_str(text.trim_end_matches('\n'));
        } else {
            out.push_str(line);
        }
        out.push('\n');
    }
    out
}

/// W'_k[m][j] as a WGSL expression (`j` a WGSL expression): W_k[m][j] for z angles, the sum of
/// the marker's three columns for xyz angles.
fn wv_expr(problem: &Problem, cfg: &KernelConfig, k: usize, m: usize, j: &str) -> String {
    let (m_count, n, cols, l_genes) = (
        problem.dof(),
        problem.markers(),
        problem.columns(),
        problem.genes(),
    );
    if problem.features.angle_mode != AngleMode::Xyz {
        w_expr(cfg, l_genes, k, &format!("{}u + {j}", m * cols))
    } else if cfg.w_in_workgroup {
        format!("wv[{}u + {j}]", k * m_count * n + m * n)
    } else {
        let b = format!("{}u + 3u * {j}", m * cols);
        format!(
            "({} + {} + {})",
            w_expr(cfg, l_genes, k, &b),
            w_expr(cfg, l_genes, k, &format!("{b} + 1u")),
            w_expr(cfg, l_genes, k, &format!("{b} + 2u"))
        )
    }
}

/// W_k[idx] as a WGSL expression (workgroup copy or the genome buffer).
fn w_expr(cfg: &KernelConfig, l_genes: usize, k: usize, idx: &str) -> String {
    if cfg.w_in_workgroup {
        format!("w[{}u + {idx}]", k * l_genes)
    } else {
        format!("genomes[(i0 + {k}u) * L + {idx}]")
    }
}

/// The constants, the workgroup declarations and the W-loading code of a frames kernel
/// (`wv_len` > 0: also the per-marker velocity weights of xyz angles).
fn preamble(problem: &Problem, cfg: &KernelConfig, wv_len: usize) -> (String, String, String) {
    preamble_rows(problem, cfg, wv_len, 1)
}

/// [`preamble`] with R partial rows per individual (1, or 1 + L for the gradient kernel).
fn preamble_rows(
    problem: &Problem,
    cfg: &KernelConfig,
    wv_len: usize,
    rows: usize,
) -> (String, String, String) {
    let (m_count, n, cols) = (problem.dof(), problem.markers(), problem.columns());
    let l_genes = problem.genes();
    let k_count = cfg.individuals as usize;
    let wg = cfg.workgroup_frames as usize;
    let t_count = problem.frames();
    let blocks = t_count.div_ceil(wg);
    let constants = format!(
        "const T: u32 = {t_count}u;\nconst N: u32 = {n}u;\nconst COLS: u32 = {cols}u;\n\
         const M: u32 = {m_count}u;\nconst L: u32 = {l_genes}u;\nconst K: u32 = {k_count}u;\n\
         const WG: u32 = {wg}u;\nconst BLOCKS: u32 = {blocks}u;\nconst R: u32 = {rows}u;\n\
         const FPS: f32 = {};",
        lit(problem.features.fps)
    );

    let mut workgroup = String::new();
    let mut load = String::new();
    if cfg.w_in_workgroup {
        let _ = writeln!(
            workgroup,
            "// W of the workgroup's K individuals, [k * L + m * COLS + c].\n\
             var<workgroup> w: array<f32, K * L>;"
        );
        let _ = writeln!(
            load,
            "    for (var x = l; x < K * L; x += WG) {{\n        w[x] = genomes[i0 * L + x];\n    }}\n    workgroupBarrier();"
        );
        if wv_len > 0 {
            let _ = writeln!(
                workgroup,
                "// Per-marker velocity weights W'_mj = W_m,3j + W_m,3j+1 + W_m,3j+2, [k * M * N + m * N + j].\n\
                 var<workgroup> wv: array<f32, K * M * N>;"
            );
            let _ = writeln!(
                load,
                "    for (var x = l; x < K * M * N; x += WG) {{\n        let k = x / (M * N);\n        \
                 let mj = x % (M * N);\n        let base = k * L + (mj / N) * COLS + 3u * (mj % N);\n        \
                 wv[x] = w[base] + w[base + 1u] + w[base + 2u];\n    }}\n    workgroupBarrier();"
            );
        }
    }
    (constants, workgroup, load)
}

/// θ̂ = Wθ, θ̂' = Wθ' and θ̂'' = Wθ'' of frame lt for individuals 0..K as a{k}_{m}, v{k}_{m},
/// c{k}_{m} (binding 4 holds (θ', θ'') per column, as for the violations).
fn angle_series(b: &mut String, problem: &Problem, cfg: &KernelConfig, k_count: usize) {
    let (m_count, cols, l_genes) = (problem.dof(), problem.columns(), problem.genes());
    for k in 0..k_count {
        for m in 0..m_count {
            let _ = writeln!(
                b,
                "    var a{k}_{m} = 0.0;\n    var v{k}_{m} = 0.0;\n    var c{k}_{m} = 0.0;"
            );
        }
    }
    let _ = writeln!(
        b,
        "    for (var c = 0u; c < COLS; c++) {{\n        let th = theta[c * sl + lt];\n        \
         let dd = q[c * sl + lt];"
    );
    for k in 0..k_count {
        for m in 0..m_count {
            let w = w_expr(cfg, l_genes, k, &format!("{}u + c", m * cols));
            let _ = writeln!(
                b,
                "        let w{k}_{m} = {w};\n        a{k}_{m} += w{k}_{m} * th;\n        \
                 v{k}_{m} += w{k}_{m} * dd.x;\n        c{k}_{m} += w{k}_{m} * dd.y;"
            );
        }
    }
    let _ = writeln!(b, "    }}");
}

/// The §10 violations kernel for `problem` (θ̂ linear in θ: no EJDM-JL limit;
/// `shaders/violations.wgsl` filled): the bindings, dispatch and reduction of
/// [`frames_kernel`], with binding 4 (`q`) holding
/// (θ', θ'', 0, 0) per angle column, `[c * seg_len + t]` — numpy.gradient of θ over Δ = k/fps
/// and of that again, so θ̂' = W θ' and θ̂'' = W θ'' — and binding 5 unused. Per frame and
/// individual it writes g_pos + g_vel + g_acc + g_floor + g_coll (the kinds that count) into
/// the reduction, so the evaluator's sum / T is G. Capsules as in §10: link i's d-leg from
/// o_{i−1} to the corner c_i, its a-leg from c_i to o_i, legs under 1e-6 m dropped.
pub fn violations_kernel(problem: &Problem, cfg: &KernelConfig) -> String {
    assert!(
        !problem.params.kind.limited(),
        "the violations kernel needs θ̂ linear in θ"
    );
    let m_count = problem.dof();
    let k_count = cfg.individuals as usize;
    let wg = cfg.workgroup_frames as usize;
    let (constants, workgroup, load) = preamble(problem, cfg, 0);
    let fp = &problem.feasibility;
    let [pos_on, vel_on, acc_on, floor_on, coll_on] = fp.constraints.mask();
    let joints = &problem.robot.joints;
    let capsules = crate::feasibility::Capsules::new(&problem.robot);
    let legs = &capsules.legs;
    let mut b = String::new();
    angle_series(&mut b, problem, cfg, k_count);
    for k in 0..k_count {
        let _ = writeln!(b, "    var g{k} = 0.0;");
        for (m, j) in joints.iter().enumerate() {
            if pos_on {
                let _ = writeln!(
                    b,
                    "    g{k} += max(0.0, a{k}_{m} - {}) + max(0.0, {} - a{k}_{m});",
                    lit(j.hi),
                    lit(j.lo)
                );
            }
            if vel_on {
                let _ = writeln!(
                    b,
                    "    g{k} += max(0.0, abs(v{k}_{m}) - {}) * {};",
                    lit(j.vmax),
                    lit(1.0 / j.vmax)
                );
            }
            if let Some(amax) = j.amax.filter(|_| acc_on) {
                let _ = writeln!(
                    b,
                    "    g{k} += max(0.0, abs(c{k}_{m}) - {}) * {};",
                    lit(amax),
                    lit(1.0 / amax)
                );
            }
        }
        let floor = fp.floor.filter(|_| floor_on);
        let collide = coll_on && !capsules.pairs.is_empty();
        if floor.is_some() || collide {
            let args: Vec<String> = (0..m_count).map(|m| format!("a{k}_{m}")).collect();
            let _ = writeln!(b, "    let P{k} = fk({});", args.join(", "));
            // Leg ends of link i: d-leg o_{i−1} → c_i, a-leg c_i → o_i.
            let origin = |i: usize| {
                if i == 0 {
                    first_joint(problem).0
                } else {
                    format!("P{k}[{}]", i - 1)
                }
            };
            let leg = |i: usize, l: usize| -> (String, String) {
                let corner = format!("P{k}[{}]", m_count + i);
                if l == 0 {
                    (origin(i), corner)
                } else {
                    (corner, format!("P{k}[{i}]"))
                }
            };
            if let Some(zf) = floor {
                for (i, lg) in legs.iter().enumerate().skip(1) {
                    for (l, &present) in lg.iter().enumerate() {
                        if present {
                            let (a, e) = leg(i, l);
                            let _ = writeln!(
                                b,
                                "    g{k} += max(0.0, {} - min(({a}).z, ({e}).z));",
                                lit(zf + joints[i].radius)
                            );
                        }
                    }
                }
            }
            if collide {
                for &(j, kk) in &capsules.pairs {
                    let reach = lit(joints[j].radius + joints[kk].radius);
                    for lj in 0..2 {
                        for lk in 0..2 {
                            if legs[j][lj] && legs[kk][lk] {
                                let (a0, a1) = leg(j, lj);
                                let (b0, b1) = leg(kk, lk);
                                let _ = writeln!(
                                    b,
                                    "    g{k} += max(0.0, {reach} - segment_distance({a0}, {a1}, {b0}, {b1}));"
                                );
                            }
                        }
                    }
                }
            }
        }
        let _ = writeln!(b, "    red[{}u + l] = select(0.0, g{k}, t < T);", k * wg);
    }
    fill(
        &VIOLATIONS,
        &[
            ("CONSTANTS", &constants),
            ("WORKGROUP", &workgroup),
            ("FK", &fk_function(problem, FkExtra::Corners)),
            ("LOAD_W", &load),
            ("BODY", &b),
        ],
    )
}

/// The §13 gradient of G (θ̂ linear in θ, K = 1; `shaders/violations_gradient.wgsl` filled):
/// the bindings of [`violations_kernel`] (θ', θ'' in binding 4) and the rows of
/// [`gradient_kernel`], row 0 the G sum, row 1 + m·COLS + c the sum of ∂G/∂W_mc. The body
/// generated here computes the frame's G and its adjoints on θ̂, θ̂' and θ̂'' (the template's
/// header says how); the template sums them into the rows.
pub fn violation_gradient_kernel(problem: &Problem, cfg: &KernelConfig) -> String {
    assert!(
        !problem.params.kind.limited(),
        "the violations' gradient kernel needs θ̂ linear in θ"
    );
    assert!(cfg.individuals == 1, "the gradient kernels take K = 1");
    let m_count = problem.dof();
    let l_genes = problem.genes();
    let (constants, workgroup, load) = preamble_rows(problem, cfg, 0, 1 + l_genes);
    let fp = &problem.feasibility;
    let [pos_on, vel_on, acc_on, floor_on, coll_on] = fp.constraints.mask();
    let joints = &problem.robot.joints;
    let capsules = crate::feasibility::Capsules::new(&problem.robot);
    let legs = &capsules.legs;
    let mut b = String::new();
    angle_series(&mut b, problem, cfg, 1);
    let _ = writeln!(b, "    var gv = 0.0;");
    for (m, j) in joints.iter().enumerate() {
        let _ = writeln!(
            b,
            "    var da{m} = 0.0;\n    var dv{m} = 0.0;\n    var dc{m} = 0.0;"
        );
        if pos_on {
            let (hi, lo) = (lit(j.hi), lit(j.lo));
            let _ = writeln!(
                b,
                "    gv += max(0.0, a0_{m} - {hi}) + max(0.0, {lo} - a0_{m});
    da{m} = select(0.0, 1.0, a0_{m} > {hi}) - select(0.0, 1.0, a0_{m} < {lo});"
            );
        }
        if vel_on {
            let (vmax, inv) = (lit(j.vmax), lit(1.0 / j.vmax));
            let _ = writeln!(
                b,
                "    gv += max(0.0, abs(v0_{m}) - {vmax}) * {inv};
    dv{m} = select(0.0, sign(v0_{m}) * {inv}, abs(v0_{m}) > {vmax});"
            );
        }
        if let Some(amax) = j.amax.filter(|_| acc_on) {
            let (amax, inv) = (lit(amax), lit(1.0 / amax));
            let _ = writeln!(
                b,
                "    gv += max(0.0, abs(c0_{m}) - {amax}) * {inv};
    dc{m} = select(0.0, sign(c0_{m}) * {inv}, abs(c0_{m}) > {amax});"
            );
        }
    }
    let floor = fp.floor.filter(|_| floor_on);
    let collide = coll_on && !capsules.pairs.is_empty();
    if floor.is_some() || collide {
        let args: Vec<String> = (0..m_count).map(|m| format!("a0_{m}")).collect();
        let _ = writeln!(b, "    let P = fk({});", args.join(", "));
        // Leg ends of link i: d-leg o_{i−1} → c_i, a-leg c_i → o_i; their adjoints ge{i}_{leg}_{end}.
        let origin = |i: usize| {
            if i == 0 {
                first_joint(problem).0
            } else {
                format!("P[{}]", i - 1)
            }
        };
        let corner = |i: usize| format!("P[{}]", m_count + i);
        let end_at = |i: usize, l: usize, e: usize| match (l, e) {
            (0, 0) => origin(i),
            (1, 1) => format!("P[{i}]"),
            _ => corner(i),
        };
        for (i, lg) in legs.iter().enumerate() {
            for (l, &present) in lg.iter().enumerate() {
                if present {
                    let _ = writeln!(
                        b,
                        "    var ge{i}_{l}_0 = vec3<f32>(0.0);\n    var ge{i}_{l}_1 = vec3<f32>(0.0);"
                    );
                }
            }
        }
        if let Some(zf) = floor {
            for (i, lg) in legs.iter().enumerate().skip(1) {
                for (l, &present) in lg.iter().enumerate() {
                    if present {
                        let (a, e) = (end_at(i, l, 0), end_at(i, l, 1));
                        let _ = writeln!(
                            b,
                            "    let fl{i}_{l} = {} - min(({a}).z, ({e}).z);
    gv += max(0.0, fl{i}_{l});
    ge{i}_{l}_0.z -= select(0.0, 1.0, fl{i}_{l} > 0.0 && ({a}).z <= ({e}).z);
    ge{i}_{l}_1.z -= select(0.0, 1.0, fl{i}_{l} > 0.0 && ({a}).z > ({e}).z);",
                            lit(zf + joints[i].radius)
                        );
                    }
                }
            }
        }
        if collide {
            for &(j, kk) in &capsules.pairs {
                let reach = lit(joints[j].radius + joints[kk].radius);
                for lj in 0..2 {
                    for lk in 0..2 {
                        if legs[j][lj] && legs[kk][lk] {
                            let (a0, a1) = (end_at(j, lj, 0), end_at(j, lj, 1));
                            let (b0, b1) = (end_at(kk, lk, 0), end_at(kk, lk, 1));
                            let id = format!("{j}_{lj}_{kk}_{lk}");
                            let _ = writeln!(
                                b,
                                "    let st{id} = closest_st({a0}, {a1}, {b0}, {b1});
    let cv{id} = ({a0} + ({a1} - {a0}) * st{id}.x) - ({b0} + ({b1} - {b0}) * st{id}.y);
    let cd{id} = sqrt(dot(cv{id}, cv{id}));
    gv += max(0.0, {reach} - cd{id});
    let n{id} = select(vec3<f32>(0.0), cv{id} * (-1.0 / cd{id}), {reach} - cd{id} > 0.0 && cd{id} >= 1e-5);
    ge{j}_{lj}_0 += n{id} * (1.0 - st{id}.x);
    ge{j}_{lj}_1 += n{id} * st{id}.x;
    ge{kk}_{lk}_0 -= n{id} * (1.0 - st{id}.y);
    ge{kk}_{lk}_1 -= n{id} * st{id}.y;"
                            );
                        }
                    }
                }
            }
        }
        // Backward from the tip: link j's end and link j + 1's origin and corner move with
        // joints ≤ j.
        let _ = writeln!(
            b,
            "    var force = vec3<f32>(0.0);\n    var moment = vec3<f32>(0.0);"
        );
        for j in (0..m_count).rev() {
            let mut ends = Vec::new();
            if legs[j][1] {
                ends.push((format!("ge{j}_1_1"), end_at(j, 1, 1)));
            }
            if j + 1 < m_count {
                let i = j + 1;
                if legs[i][0] {
                    ends.push((format!("ge{i}_0_0"), end_at(i, 0, 0)));
                    ends.push((format!("ge{i}_0_1"), end_at(i, 0, 1)));
                }
                if legs[i][1] {
                    ends.push((format!("ge{i}_1_0"), end_at(i, 1, 0)));
                }
            }
            for (g, x) in &ends {
                let _ = writeln!(b, "    force += {g};\n    moment += cross({x}, {g});");
            }
            let o = if j == 0 {
                first_joint(problem).0
            } else {
                format!("P[{}]", j - 1)
            };
            let axis = if j == 0 {
                first_joint(problem).1
            } else {
                format!("P[{}]", 2 * m_count + j - 1)
            };
            let lever = if problem.kinematics.links[j].prismatic {
                "force".to_string()
            } else {
                format!("moment - cross({o}, force)")
            };
            let _ = writeln!(b, "    da{j} += dot({axis}, {lever});");
        }
    }
    for m in 0..m_count {
        let _ = writeln!(
            b,
            "    adj[{m}u * WG + l] = select(0.0, da{m}, t < T);
    adj_v[{m}u * WG + l] = select(0.0, dv{m}, t < T);
    adj_c[{m}u * WG + l] = select(0.0, dc{m}, t < T);"
        );
    }
    fill(
        &VIOLATIONS_GRADIENT,
        &[
            ("CONSTANTS", &constants),
            ("WORKGROUP", &workgroup),
            ("FK", &fk_function(problem, FkExtra::CornersAxes)),
            ("LOAD_W", &load),
            ("BODY", &b),
        ],
    )
}

/// Bytes of workgroup memory the violations' gradient kernel declares: the tree, three adjoints
/// per joint and frame, and W.
pub fn violation_gradient_workgroup_bytes(problem: &Problem, cfg: &KernelConfig) -> u64 {
    let wg = cfg.workgroup_frames as u64;
    let m = problem.dof() as u64;
    let w = if cfg.w_in_workgroup {
        problem.genes() as u64
    } else {
        0
    };
    4 * (wg * (1 + 3 * m) + w)
}

/// Bytes of workgroup memory the gradient kernel declares: the fitness tree, ∂f/∂θ̂ (M per
/// frame), with weighted V the velocity directions (M vec3 per frame, 16-byte stride), and W.
pub fn gradient_workgroup_bytes(problem: &Problem, cfg: &KernelConfig) -> u64 {
    let wg = cfg.workgroup_frames as u64;
    let m = problem.dof() as u64;
    let res = if weighted_v(problem) { 4 * m } else { 0 };
    let w = if cfg.w_in_workgroup {
        (problem.genes() + separate_wv(problem)) as u64
    } else {
        0
    };
    4 * (wg * (1 + m + res) + w)
}

/// The §13 gradient kernel for `problem` (K = 1; `shaders/fitness_gradient.wgsl` filled): the
/// bindings, dispatch and reduction of [`frames_kernel`], with R = 1 + L partial
/// rows per individual: row 0 the fitness sum, row 1 + m·COLS + c the sum of ∂f/∂W_mc.
///
/// Per frame the adjoint of [`crate::gradient`]: each joint position's adjoint gₘ (the D and E
/// terms' unit vectors times their weights), forces and moments summed from the tip, then
/// ∂f/∂θ̂_j = z_{j−1} · (Σ_{m≥j} pₘ × gₘ − o_{j−1} × Σ_{m≥j} gₘ) times the limit's slope,
/// into workgroup memory with the weighted V term's directions rₘ = λ Σ_j (uₘ − q̇ⱼ)/|uₘ − q̇ⱼ|.
/// After a barrier each invocation sums, for its genes x = l, l + WG, …, the workgroup's WG
/// frames of ∂f/∂θ̂_m θ_c (+ rₘ · q̇ₖ for the velocity column k of c) in order: a short f32
/// sum per block, then the pairwise reduction over blocks and f64 on the host, as for f.
///
/// Kinematic V couples neighbouring frames (ṗ = numpy.gradient(p) · FPS): p_m(t) enters ṗ_m(τ)
/// for τ = t − 1, t, t + 1, so per τ the invocation recomputes ṗ(τ) from the forward
/// kinematics at its stencil's ends (frames t − 2 … t + 2, hence the segments' two-frame
/// halo), its directions rₘ(τ) = λ Σ_j (ṗₘ − q̇ⱼ)/|ṗₘ − q̇ⱼ|, and adds rₘ(τ) · ∂ṗₘ(τ)/∂pₘ(t)
/// (±FPS / span, 0 for a τ outside the motion) to gₘ; V(t) itself (τ = t) enters f.
pub fn gradient_kernel(problem: &Problem, cfg: &KernelConfig) -> String {
    assert!(cfg.individuals == 1, "the gradient kernel takes K = 1");
    let (m_count, n, cols) = (problem.dof(), problem.markers(), problem.columns());
    let l_genes = problem.genes();
    let params = &problem.params;
    let Terms {
        wd,
        wvl,
        we,
        use_d,
        use_v,
        use_e,
    } = terms(problem);
    let weighted = weighted_v(problem);
    let kinematic = use_v && !weighted;
    let xyz = problem.features.angle_mode == AngleMode::Xyz;
    let (constants, mut workgroup, load) =
        preamble_rows(problem, cfg, separate_wv(problem), 1 + l_genes);
    if weighted {
        workgroup.push_str(
            "// λ Σ_j (u_m − q̇_j) / |u_m − q̇_j| of the workgroup's frames, [m * WG + l].
var<workgroup> res: array<vec3<f32>, M * WG>;
",
        );
    }
    let w_at = |idx: &str| w_expr(cfg, l_genes, 0, idx);
    let free = problem.mapping == Mapping::Free;
    let mut b = String::new();
    if free {
        // §15: θ̂(tc) itself from the genome.
        for m in 0..m_count {
            let _ = writeln!(b, "    let a{m} = {};", w_at(&format!("tc * M + {m}u")));
        }
    } else {
        for m in 0..m_count {
            let _ = writeln!(b, "    var a{m} = 0.0;");
        }
        let _ = writeln!(
            b,
            "    for (var c = 0u; c < COLS; c++) {{
        let th = theta[c * sl + lt];"
        );
        for m in 0..m_count {
            let _ = writeln!(
                b,
                "        a{m} += {} * th;",
                w_at(&format!("{}u + c", m * cols))
            );
        }
        let _ = writeln!(b, "    }}");
    }
    // The limit's slope: 1 inside the JL range, γ (scale) or 0 (clamp) outside.
    for (m, j) in problem.robot.joints.iter().enumerate() {
        if params.kind.limited() {
            let (lo, hi) = (lit(j.jl_range().0), lit(j.jl_range().1));
            let out = match params.jl_mode {
                JlMode::Scale => lit(params.jl_gamma),
                JlMode::Clamp => "0.0".into(),
            };
            let _ = writeln!(
                b,
                "    let s{m} = select(1.0, {out}, a{m} >= {hi} || a{m} < {lo});"
            );
        }
    }
    let args: Vec<String> = (0..m_count).map(|m| format!("a{m}")).collect();
    let _ = writeln!(
        b,
        "    let P = fk({});
    var fv = 0.0;",
        args.join(", ")
    );
    for m in 0..m_count {
        let _ = writeln!(b, "    var g{m} = vec3<f32>(0.0);");
    }
    if use_d {
        let _ = writeln!(
            b,
            "    for (var j = 0u; j < N; j++) {{
        let x = q[j * sl + lt].xyz;"
        );
        for m in 0..m_count {
            let _ = writeln!(
                b,
                "        let dp{m} = P[{m}] - x;
        let ld{m} = sqrt(dot(dp{m}, dp{m}));
                         fv += {wd} * ld{m};
        g{m} += select(vec3<f32>(0.0), dp{m} * ({wd} / ld{m}), ld{m} > 0.0);",
                wd = lit(wd)
            );
        }
        let _ = writeln!(b, "    }}");
    }
    if use_e {
        for (i, &(m, j)) in problem.features.pairs.iter().enumerate() {
            let _ = writeln!(
                b,
                "    let de{i} = P[{m}] - q[{j}u * sl + lt].xyz;
    let le{i} = sqrt(dot(de{i}, de{i}));
                     fv += {we} * le{i};
    g{m} += select(vec3<f32>(0.0), de{i} * ({we} / le{i}), le{i} > 0.0);",
                we = lit(we)
            );
        }
    }
    if kinematic {
        kinematic_adjoint(&mut b, problem, cfg, wvl);
    }
    if weighted {
        for m in 0..m_count {
            let _ = writeln!(
                b,
                "    var u{m} = vec3<f32>(0.0);
    var r{m} = vec3<f32>(0.0);"
            );
        }
        let _ = writeln!(
            b,
            "    for (var j = 0u; j < N; j++) {{
        let y = qd[j * sl + lt].xyz;"
        );
        for m in 0..m_count {
            let _ = writeln!(
                b,
                "        u{m} += {} * y;",
                wv_expr(problem, cfg, 0, m, "j")
            );
        }
        let _ = writeln!(b, "    }}");
        let _ = writeln!(
            b,
            "    for (var j = 0u; j < N; j++) {{
        let y = qd[j * sl + lt].xyz;"
        );
        for m in 0..m_count {
            let _ = writeln!(
                b,
                "        let dv{m} = u{m} - y;
        let lv{m} = sqrt(dot(dv{m}, dv{m}));
                         fv += {wvl} * lv{m};
        r{m} += select(vec3<f32>(0.0), dv{m} * ({wvl} / lv{m}), lv{m} > 0.0);",
                wvl = lit(wvl)
            );
        }
        let _ = writeln!(b, "    }}");
        for m in 0..m_count {
            let _ = writeln!(
                b,
                "    res[{m}u * WG + l] = select(vec3<f32>(0.0), r{m}, t < T);"
            );
        }
    }
    // Backward from the tip: force F = Σ_{m≥j} gₘ, moment Σ_{m≥j} pₘ × gₘ.
    let _ = writeln!(
        b,
        "    var force = vec3<f32>(0.0);
    var moment = vec3<f32>(0.0);"
    );
    for j in (0..m_count).rev() {
        let _ = writeln!(
            b,
            "    force += g{j};
    moment += cross(P[{j}], g{j});"
        );
        // Joint j's origin and axis: p_{j−1} and z_j, fixed for the first joint.
        let origin = if j == 0 {
            first_joint(problem).0
        } else {
            format!("P[{}]", j - 1)
        };
        let lever = if problem.kinematics.links[j].prismatic {
            "force".to_string()
        } else {
            format!("moment - cross({origin}, force)")
        };
        let axis = if j == 0 {
            first_joint(problem).1
        } else {
            format!("P[{}]", m_count + j - 1)
        };
        let slope = if params.kind.limited() {
            format!(" * s{j}")
        } else {
            String::new()
        };
        let _ = writeln!(
            b,
            "    adj[{j}u * WG + l] = select(0.0, dot({axis}, {lever}){slope}, t < T);"
        );
    }
    // Rows 1 … L of the block.
    let mut rows = String::new();
    if free {
        // §15: ∂f/∂θ̂(t) is frame t's alone: its M rows get this block's entry, the other
        // blocks' entries of those rows stay as the host cleared them (0).
        rows.push_str(
            "    if t < T {
        for (var m = 0u; m < M; m++) {
            partials[(i0 * R + 1u + t * M + m) * BLOCKS + blk] = adj[m * WG + l];
        }
    }
",
        );
    } else {
        rows.push_str(
            "    for (var x = l; x < L; x += WG) {
        let m = x / COLS;
        let c = x % COLS;
        var s = 0.0;
        for (var f = 0u; f < WG; f++) {
            let lf = min(blk * WG + f, T - 1u) - params.seg_base;
            s += adj[m * WG + f] * theta[c * sl + lf];
        }
",
        );
        if weighted {
            // Columns of marker k: c = k (z angles) or 3k, 3k + 1, 3k + 2 (xyz); the bias
            // column has no velocity.
            let (vcols, k) = if xyz { (3 * n, "c / 3u") } else { (n, "c") };
            let _ = writeln!(
                rows,
                "        if c < {vcols}u {{
            let k = {k};
            for (var f = 0u; f < WG; f++) {{
                let lf = min(blk * WG + f, T - 1u) - params.seg_base;
                s += dot(res[m * WG + f], qd[k * sl + lf].xyz);
            }}
        }}"
            );
        }
        rows.push_str(
            "        partials[(i0 * R + 1u + x) * BLOCKS + blk] = s;
    }
",
        );
    }
    fill(
        &FITNESS_GRADIENT,
        &[
            ("CONSTANTS", &constants),
            ("WORKGROUP", &workgroup),
            ("FK", &fk_function(problem, FkExtra::Axes)),
            ("LOAD_W", &load),
            ("BODY", &b),
            ("ROWS", &rows),
        ],
    )
}

/// The kinematic V term of [`gradient_kernel`] at frame tc: its value into `fv` and its
/// adjoint into g0 … g{M−1}, from τ = tc − 1, tc, tc + 1. The forward kinematics runs once per
/// neighbour frame tc + d (d = ±1, ±2, clamped to the motion; P is frame tc's); each stencil
/// end then picks its frame's positions by offset.
fn kinematic_adjoint(b: &mut String, problem: &Problem, cfg: &KernelConfig, wvl: f64) {
    let (m_count, cols, l_genes) = (problem.dof(), problem.columns(), problem.genes());
    let wvl = lit(wvl);
    let near = [(-2, "m2"), (-1, "m1"), (1, "p1"), (2, "p2")];
    for (d, name) in near {
        let _ = writeln!(
            b,
            "    let x{name} = u32(clamp(i32(tc) + ({d}), 0, i32(T) - 1)) - params.seg_base;"
        );
        for m in 0..m_count {
            let _ = writeln!(b, "    var a{name}_{m} = 0.0;");
        }
    }
    if problem.mapping == Mapping::Free {
        for (_, name) in near {
            for m in 0..m_count {
                let w = w_expr(
                    cfg,
                    l_genes,
                    0,
                    &format!("(x{name} + params.seg_base) * M + {m}u"),
                );
                let _ = writeln!(b, "    a{name}_{m} = {w};");
            }
        }
    } else {
        let _ = writeln!(b, "    for (var c = 0u; c < COLS; c++) {{");
        for (_, name) in near {
            let _ = writeln!(b, "        let th{name} = theta[c * sl + x{name}];");
        }
        for m in 0..m_count {
            let w = w_expr(cfg, l_genes, 0, &format!("{}u + c", m * cols));
            let _ = writeln!(b, "        let wk{m} = {w};");
            for (_, name) in near {
                let _ = writeln!(b, "        a{name}_{m} += wk{m} * th{name};");
            }
        }
        let _ = writeln!(b, "    }}");
    }
    for (_, name) in near {
        let a: Vec<String> = (0..m_count).map(|m| format!("a{name}_{m}")).collect();
        let _ = writeln!(b, "    let P{name} = fk({});", a.join(", "));
    }
    // Joint m's position at offset o ∈ −2 … 2 from tc.
    let at = |o: &str, m: usize| {
        format!(
            "select(select(select(select(Pm2[{m}], Pm1[{m}], {o} == -1), P[{m}], {o} == 0), \
             Pp1[{m}], {o} == 1), Pp2[{m}], {o} == 2)"
        )
    };
    for (e, name) in [(-1, "m"), (0, "z"), (1, "p")] {
        let _ = writeln!(
            b,
            "    // τ = tc {e:+}: ṗ(τ) = (p(hi) − p(lo)) · hs; ∂ṗ(τ)/∂p(tc) = cf.
    let te{name} = i32(tc) + ({e});
    let tau{name} = u32(clamp(te{name}, 0, i32(T) - 1));
    let lo{name} = select(tau{name} - 1u, 0u, tau{name} == 0u);
    let hi{name} = select(tau{name} + 1u, T - 1u, tau{name} == T - 1u);
    let ol{name} = i32(lo{name}) - i32(tc);
    let oh{name} = i32(hi{name}) - i32(tc);
    let hs{name} = FPS / f32(hi{name} - lo{name});
    let cf{name} = select(0.0, hs{name}, te{name} >= 0 && te{name} < i32(T))
        * (select(0.0, 1.0, oh{name} == 0) - select(0.0, 1.0, ol{name} == 0));"
        );
        for m in 0..m_count {
            let _ = writeln!(
                b,
                "    let u{name}{m} = ({} - {}) * hs{name};
    var r{name}{m} = vec3<f32>(0.0);",
                at(&format!("oh{name}"), m),
                at(&format!("ol{name}"), m)
            );
        }
        let _ = writeln!(
            b,
            "    for (var j = 0u; j < N; j++) {{
        let y = qd[j * sl + tau{name} - params.seg_base].xyz;"
        );
        for m in 0..m_count {
            let _ = writeln!(
                b,
                "        let dv{name}{m} = u{name}{m} - y;
        let lv{name}{m} = sqrt(dot(dv{name}{m}, dv{name}{m}));
        r{name}{m} += select(vec3<f32>(0.0), dv{name}{m} * ({wvl} / lv{name}{m}), lv{name}{m} > 0.0);"
            );
            if e == 0 {
                let _ = writeln!(b, "        fv += {wvl} * lv{name}{m};");
            }
        }
        let _ = writeln!(b, "    }}");
        for m in 0..m_count {
            let _ = writeln!(b, "    g{m} += r{name}{m} * cf{name};");
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn symbolic_terms_fold_constants() {
        let s = Sym::var(1.0, "c0").mul(&Sym::constant(0.5));
        assert_eq!(s.expr(), "0.5 * c0");
        let z = Sym::var(0.0, "c0").add(Sym::constant(-2.0));
        assert_eq!(z.expr(), "-2.0");
        assert_eq!(lit(1e-5), "1e-5");
        assert_eq!(lit(3.0), "3.0");
    }
}
