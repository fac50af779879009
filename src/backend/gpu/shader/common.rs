//! What the four generators share: which terms a problem has, WGSL literals, the symbolic
//! forward kinematics (terms that are zero or ±1 folded away), W and W' as expressions, the
//! rows' preamble and the per-frame angle series.

use super::*;

/// The fitness terms a kernel sums (§6): the weights of D, λ·V and E, and which are used (E
/// only with pairs); μ and c of the motion term K (§16).
pub(super) struct Terms {
    pub(super) wd: f64,
    pub(super) wvl: f64,
    pub(super) we: f64,
    pub(super) use_d: bool,
    pub(super) use_v: bool,
    pub(super) use_e: bool,
    pub(super) motion: Option<Motion>,
}

/// The motion term K = (mean_m |ṗ_m| − c·v̄_h)² of §16 with its weight μ.
#[derive(Clone, Copy)]
pub(super) struct Motion {
    pub(super) weight: f64,
    pub(super) gain: f64,
}

pub(super) fn terms(problem: &Problem) -> Terms {
    let TermWeights { d, v, e } = problem.params.kind.weights();
    Terms {
        wd: d,
        wvl: v * problem.params.velocity_weight,
        we: e,
        use_d: d != 0.0,
        use_v: v != 0.0,
        use_e: e != 0.0 && !problem.features.pairs.is_empty(),
        motion: (problem.params.motion_weight != 0.0).then_some(Motion {
            weight: problem.params.motion_weight,
            gain: problem.params.motion_gain,
        }),
    }
}

/// WGSL that declares `sh{k}` for individuals 0..K: how each genome's placement genes (after
/// W, `--place auto`, §16) move the markers of D and E, o − from with o clamped to the bound;
/// nothing without placement.
pub(super) fn placement_shifts(
    b: &mut String,
    problem: &Problem,
    cfg: &KernelConfig,
    k_count: usize,
) {
    let Some(p) = &problem.placement else {
        return;
    };
    let (l_genes, lw) = (problem.genes(), problem.matrix_genes());
    let bound = lit(p.bound);
    for k in 0..k_count {
        let c: Vec<String> = (0..3)
            .map(|i| {
                format!(
                    "clamp({}, -{bound}, {bound}) - {}",
                    w_expr(cfg, l_genes, k, &format!("{}u", lw + i)),
                    lit(p.from[i])
                )
            })
            .collect();
        let _ = writeln!(b, "    let sh{k} = vec3<f32>({});", c.join(", "));
    }
}

/// Joint `m`'s point of individual `k` (`p{k}[m]`, or `{name}[m]` when given) as D and E see it:
/// less the placement's shift when placed (§16).
pub(super) fn placed_point(problem: &Problem, point: &str, k: usize) -> String {
    if problem.placement.is_some() {
        format!("({point} - sh{k})")
    } else {
        point.to_string()
    }
}

/// WGSL that sets `{v}` to v̄_h of the frame whose stencil ends are the segment-local rows
/// `lo`, `hi` at rate `hs` (FPS / span): mean_j |q_j(hi) − q_j(lo)| · hs (§16).
pub(super) fn human_speed(v: &str, lo: &str, hi: &str, hs: &str) -> String {
    format!(
        "    var {v} = 0.0;
    for (var j = 0u; j < N; j++) {{
        let dq = q[j * sl + {hi}].xyz - q[j * sl + {lo}].xyz;
        {v} += sqrt(dot(dq, dq));
    }}
    {v} = {v} * {hs} / f32(N);
"
    )
}

/// Whether V is the weighted variant and is used at all.
pub(super) fn weighted_v(problem: &Problem) -> bool {
    problem.params.kind.weights().uses_velocity()
        && problem.params.velocity == VelocityMode::Weighted
}

/// Floats of a separate W' array per individual (xyz angles with weighted V), else 0.
pub(super) fn separate_wv(problem: &Problem) -> usize {
    if weighted_v(problem) && problem.features.angle_mode == AngleMode::Xyz {
        problem.dof() * problem.markers()
    } else {
        0
    }
}

/// Joint 1's origin p_0 and axis z_1 as WGSL constants (fixed: C_1 of the kinematic model).
pub(super) fn first_joint(problem: &Problem) -> (String, String) {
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
pub(super) fn lit(x: f64) -> String {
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
pub(super) fn snap(x: f64) -> f64 {
    for v in [0.0, 1.0, -1.0] {
        if (x - v).abs() < 1e-12 {
            return v;
        }
    }
    x
}

/// A sum of terms coef · product-of-variables, for the symbolic forward kinematics.
#[derive(Debug, Clone, Default)]
pub(super) struct Sym(Vec<(f64, Vec<String>)>);

impl Sym {
    pub(super) fn constant(c: f64) -> Sym {
        if c == 0.0 {
            Sym::default()
        } else {
            Sym(vec![(c, vec![])])
        }
    }
    pub(super) fn var(c: f64, name: &str) -> Sym {
        if c == 0.0 {
            Sym::default()
        } else {
            Sym(vec![(c, vec![name.to_string()])])
        }
    }
    pub(super) fn mul(&self, o: &Sym) -> Sym {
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
    pub(super) fn add(mut self, o: Sym) -> Sym {
        self.0.extend(o.0);
        self
    }
    pub(super) fn expr(&self) -> String {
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
    pub(super) fn materialise(self, name: &str, code: &mut String) -> Sym {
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
pub(super) enum FkExtra {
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
pub(super) fn fk_function(problem: &Problem, extra: FkExtra) -> String {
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

/// W'_k[m][j] as a WGSL expression (`j` a WGSL expression): W_k[m][j] for z angles, the sum of
/// the marker's three columns for xyz angles.
pub(super) fn wv_expr(
    problem: &Problem,
    cfg: &KernelConfig,
    k: usize,
    m: usize,
    j: &str,
) -> String {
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
pub(super) fn w_expr(cfg: &KernelConfig, l_genes: usize, k: usize, idx: &str) -> String {
    if cfg.w_in_workgroup {
        format!("w[{}u + {idx}]", k * l_genes)
    } else {
        format!("genomes[(i0 + {k}u) * L + {idx}]")
    }
}

/// The constants, the workgroup declarations and the W-loading code of a frames kernel
/// (`wv_len` > 0: also the per-marker velocity weights of xyz angles).
pub(super) fn preamble(
    problem: &Problem,
    cfg: &KernelConfig,
    wv_len: usize,
) -> (String, String, String) {
    preamble_rows(problem, cfg, wv_len, 1)
}

/// [`preamble`] with R partial rows per individual (1, or 1 + L for the gradient kernel).
pub(super) fn preamble_rows(
    problem: &Problem,
    cfg: &KernelConfig,
    wv_len: usize,
    rows: usize,
) -> (String, String, String) {
    let (m_count, n, cols) = (problem.dof(), problem.markers(), problem.columns());
    let l_genes = problem.genes();
    // W's (or θ̂'s) genes; the placement's three (§16) follow up to L.
    let lw = problem.matrix_genes();
    let k_count = cfg.individuals as usize;
    let wg = cfg.workgroup_frames as usize;
    let t_count = problem.frames();
    let blocks = t_count.div_ceil(wg);
    let constants = format!(
        "const T: u32 = {t_count}u;\nconst N: u32 = {n}u;\nconst COLS: u32 = {cols}u;\n\
         const M: u32 = {m_count}u;\nconst L: u32 = {l_genes}u;\nconst LW: u32 = {lw}u;\n\
         const K: u32 = {k_count}u;\n\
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
pub(super) fn angle_series(b: &mut String, problem: &Problem, cfg: &KernelConfig, k_count: usize) {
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
