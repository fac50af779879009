//! Every WGSL shader parses and validates with naga (all validation flags, no optional
//! capabilities), without a device: `reduce.wgsl` and `segment.wgsl` as they are, and each
//! kernel's template as generated — `fitness.wgsl` for every fitness function, velocity
//! variant, angle mode, joint-limit mode, K, W placement and joint count,
//! `fitness_gradient.wgsl` (§13) likewise, `violations.wgsl` and `violations_gradient.wgsl`
//! (§10, §13) for every constraint kind, with and without the floor, and the free mapping's
//! (§15). Each uniform struct's WGSL size equals its `#[repr(C)]` bytemuck mirror's, and every
//! file in `shaders/` is covered here: each template's slots and includes are checked against
//! what its generator fills, and each generated kernel is checked to be its own template.

mod common;

use mocap_retarget::backend::gpu::shader::{
    frames_kernel, gradient_kernel, gradient_workgroup_bytes, violation_gradient_kernel,
    violation_gradient_workgroup_bytes, violations_kernel, FrameParams, KernelConfig, ReduceParams,
    Template, FITNESS, FITNESS_GRADIENT, FRAMES_COMMON_WGSL, INCLUDES, REDUCE_WGSL, SEGMENT_WGSL,
    TEMPLATES, VIOLATIONS, VIOLATIONS_GRADIENT,
};
use mocap_retarget::feasibility::{Constraints, FeasibilityParams};
use mocap_retarget::fitness::{FitnessKind, FitnessParams, JlMode, Problem, VelocityMode};
use mocap_retarget::mocap::{AngleMode, Features};
use mocap_retarget::robot::Robot;

/// Parses and validates `src`, panicking with naga's report on failure.
fn validate(src: &str, what: &str) -> naga::Module {
    let module = naga::front::wgsl::parse_str(src)
        .unwrap_or_else(|e| panic!("{what}: parse error:\n{}", e.emit_to_string(src)));
    naga::valid::Validator::new(
        naga::valid::ValidationFlags::all(),
        naga::valid::Capabilities::empty(),
    )
    .validate(&module)
    .unwrap_or_else(|e| panic!("{what}: invalid:\n{}", e.emit_to_string(src)));
    module
}

/// Size in bytes of the struct named `name` in `module`.
fn struct_size(module: &naga::Module, name: &str) -> usize {
    let mut layouter = naga::proc::Layouter::default();
    layouter.update(module.to_ctx()).unwrap();
    let (handle, _) = module
        .types
        .iter()
        .find(|(_, t)| t.name.as_deref() == Some(name))
        .unwrap_or_else(|| panic!("no struct {name}"));
    layouter[handle].size as usize
}

/// A small synthetic problem: `n` markers, 40 frames, pairs (0,1), (2,3), (m-1, 0).
fn synthetic(robot: Robot, n: usize, mode: AngleMode, fp: FitnessParams) -> Problem {
    let frames = 40;
    let cols = if mode == AngleMode::Xyz { 3 * n } else { n };
    let wave = |i: usize| (i as f64 * 0.37).sin() * 0.5;
    let last = robot.dof() - 1;
    let features = Features {
        fps: 120.0,
        frames,
        names: (0..n).map(|j| format!("m{j}")).collect(),
        parents: (0..n).map(|j| j.checked_sub(1)).collect(),
        pairs: vec![(0, 1), (2, 3), (last, 0)],
        angle_mode: mode,
        bias: false,
        scale: 1.0,
        q: (0..frames * n)
            .map(|i| [wave(i), wave(i + 1), wave(i + 2)])
            .collect(),
        qd: (0..frames * n)
            .map(|i| [wave(i + 3), wave(i + 4), wave(i + 5)])
            .collect(),
        theta: (0..frames * cols).map(wave).collect(),
    };
    Problem::new(robot, features, fp).unwrap()
}

#[test]
fn reduce_shader_is_valid_and_matches_its_mirror() {
    let module = validate(REDUCE_WGSL, "reduce.wgsl");
    assert_eq!(
        struct_size(&module, "Params"),
        std::mem::size_of::<ReduceParams>()
    );
    // Both kernels share the uniform binding's minimum size.
    assert_eq!(
        std::mem::size_of::<ReduceParams>(),
        std::mem::size_of::<FrameParams>()
    );
}

#[test]
fn generated_frames_kernels_are_valid() {
    let kinds = [
        FitnessKind::Ejdm,
        FitnessKind::EjdmJl,
        FitnessKind::Bcdm,
        FitnessKind::Euclidean,
        FitnessKind::BcdmEuclidean,
    ];
    let mut count = 0;
    for robot in [
        Robot::preset("ur5").unwrap(),
        common::seven_dof("ur5-thesis"),
    ] {
        for kind in kinds {
            for velocity in [VelocityMode::Weighted, VelocityMode::Kinematic] {
                for jl_mode in [JlMode::Scale, JlMode::Clamp] {
                    if jl_mode == JlMode::Clamp && !kind.limited() {
                        continue;
                    }
                    for mode in [AngleMode::Z, AngleMode::Xyz] {
                        let fp = FitnessParams {
                            kind,
                            velocity,
                            jl_mode,
                            ..Default::default()
                        };
                        let pr = synthetic(robot.clone(), 5, mode, fp);
                        for (individuals, w_in_workgroup, workgroup_frames) in
                            [(4, true, 64), (1, false, 32), (3, true, 128)]
                        {
                            let cfg = KernelConfig {
                                workgroup_frames,
                                individuals,
                                w_in_workgroup,
                            };
                            let src = frames_kernel(&pr, &cfg);
                            let what = format!("{} {fp:?} {mode:?} {cfg:?}", robot.name);
                            assert!(
                                !src.lines().any(|l| l.trim().starts_with("//#")),
                                "{what}: placeholder left"
                            );
                            let module = validate(&src, &what);
                            assert_eq!(
                                struct_size(&module, "Params"),
                                std::mem::size_of::<FrameParams>(),
                                "{what}"
                            );
                            count += 1;
                        }
                    }
                }
            }
        }
    }
    assert!(count > 100);
}

#[test]
fn generated_violations_kernels_are_valid() {
    let mut count = 0;
    for robot in [
        Robot::preset("ur5").unwrap(),
        common::seven_dof("ur5-thesis"),
    ] {
        for mode in [AngleMode::Z, AngleMode::Xyz] {
            for kinds in ["pos", "vel", "acc", "floor", "coll", "all"] {
                for floor in [Some(0.0), None] {
                    let pr = synthetic(robot.clone(), 5, mode, FitnessParams::default())
                        .with_feasibility(FeasibilityParams {
                            constraints: Constraints::parse(kinds).unwrap(),
                            time_scale: 2.0,
                            floor,
                        })
                        .unwrap();
                    for (individuals, w_in_workgroup) in [(4, true), (1, false)] {
                        let cfg = KernelConfig {
                            workgroup_frames: 64,
                            individuals,
                            w_in_workgroup,
                        };
                        let src = violations_kernel(&pr, &cfg);
                        let what = format!("{} {kinds} {floor:?} {mode:?} {cfg:?}", robot.name);
                        assert!(
                            !src.lines().any(|l| l.trim().starts_with("//#")),
                            "{what}: placeholder left"
                        );
                        let module = validate(&src, &what);
                        assert_eq!(
                            struct_size(&module, "Params"),
                            std::mem::size_of::<FrameParams>(),
                            "{what}"
                        );
                        count += 1;
                    }
                    // Its gradient (§13): K = 1, W in workgroup memory or not.
                    for w_in_workgroup in [true, false] {
                        let cfg = KernelConfig {
                            workgroup_frames: 64,
                            individuals: 1,
                            w_in_workgroup,
                        };
                        let src = violation_gradient_kernel(&pr, &cfg);
                        let what = format!("∇G {} {kinds} {floor:?} {mode:?} {cfg:?}", robot.name);
                        assert!(
                            !src.lines().any(|l| l.trim().starts_with("//#")),
                            "{what}: placeholder left"
                        );
                        let module = validate(&src, &what);
                        assert_eq!(
                            struct_size(&module, "Params"),
                            std::mem::size_of::<FrameParams>(),
                            "{what}"
                        );
                        assert!(
                            violation_gradient_workgroup_bytes(&pr, &cfg) <= 16 * 1024,
                            "{what}"
                        );
                        count += 1;
                    }
                }
            }
        }
    }
    assert_eq!(count, 2 * 2 * 6 * 2 * (2 + 2));
}

/// The §13 gradient kernel for every fitness, both velocity variants, both JL modes, z/xyz
/// angles, 6 and 7 joints and both W placements.
#[test]
fn generated_gradient_kernels_are_valid() {
    let kinds = [
        FitnessKind::Ejdm,
        FitnessKind::EjdmJl,
        FitnessKind::Bcdm,
        FitnessKind::Euclidean,
        FitnessKind::BcdmEuclidean,
    ];
    let mut count = 0;
    for robot in [
        Robot::preset("ur5").unwrap(),
        common::seven_dof("ur5-thesis"),
    ] {
        for kind in kinds {
            for jl_mode in [JlMode::Scale, JlMode::Clamp] {
                if jl_mode == JlMode::Clamp && !kind.limited() {
                    continue;
                }
                for (mode, velocity) in [
                    (AngleMode::Z, VelocityMode::Weighted),
                    (AngleMode::Xyz, VelocityMode::Weighted),
                    (AngleMode::Z, VelocityMode::Kinematic),
                    (AngleMode::Xyz, VelocityMode::Kinematic),
                ] {
                    if velocity == VelocityMode::Kinematic && !kind.weights().uses_velocity() {
                        continue;
                    }
                    let fp = FitnessParams {
                        kind,
                        jl_mode,
                        velocity,
                        ..Default::default()
                    };
                    let pr = synthetic(robot.clone(), 5, mode, fp);
                    for w_in_workgroup in [true, false] {
                        let cfg = KernelConfig {
                            workgroup_frames: 64,
                            individuals: 1,
                            w_in_workgroup,
                        };
                        let src = gradient_kernel(&pr, &cfg);
                        let what = format!("{} {fp:?} {mode:?} {cfg:?}", robot.name);
                        assert!(
                            !src.lines().any(|l| l.trim().starts_with("//#")),
                            "{what}: placeholder left"
                        );
                        let module = validate(&src, &what);
                        assert_eq!(
                            struct_size(&module, "Params"),
                            std::mem::size_of::<FrameParams>(),
                            "{what}"
                        );
                        assert!(gradient_workgroup_bytes(&pr, &cfg) <= 16 * 1024, "{what}");
                        count += 1;
                    }
                }
            }
        }
    }
    // Robots × (6 fitness/JL variants × 2 angle modes + 3 with velocity × 2 kinematic) × W.
    assert_eq!(count, 2 * (6 * 2 + 3 * 2) * 2);
}

/// Whether `src` was generated from `template`: every line of the template that is not a slot
/// or an include appears in `src` in the template's order, and so does every line of the files
/// it includes.
fn is_from(src: &str, template: &Template) -> bool {
    let mut expected: Vec<&str> = Vec::new();
    for line in template.text.lines() {
        if let Some(file) = line.strip_prefix("//#include ") {
            let text = INCLUDES.iter().find(|(n, _)| *n == file).unwrap().1;
            expected.extend(text.lines());
        } else if !line.starts_with("//#") {
            expected.push(line);
        }
    }
    let mut lines = src.lines();
    expected
        .iter()
        .all(|want| lines.by_ref().any(|l| l.trim_end() == want.trim_end()))
}

/// Each kernel template, the name of the generator that fills it, and that generator's kernel
/// for a small problem that uses every part (UR5, every §10 kind, W in workgroup memory).
fn kernels() -> [(Template, &'static str, String); 4] {
    let p = synthetic(
        Robot::preset("ur5").unwrap(),
        6,
        AngleMode::Z,
        FitnessParams::default(),
    )
    .with_feasibility(FeasibilityParams::default())
    .unwrap();
    let cfg = KernelConfig {
        workgroup_frames: 64,
        individuals: 1,
        w_in_workgroup: true,
    };
    [
        (FITNESS, "frames_kernel", frames_kernel(&p, &cfg)),
        (
            FITNESS_GRADIENT,
            "gradient_kernel",
            gradient_kernel(&p, &cfg),
        ),
        (VIOLATIONS, "violations_kernel", violations_kernel(&p, &cfg)),
        (
            VIOLATIONS_GRADIENT,
            "violation_gradient_kernel",
            violation_gradient_kernel(&p, &cfg),
        ),
    ]
}

#[test]
fn every_shader_file_is_covered() {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/shaders");
    let mut files: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".wgsl"))
        .collect();
    files.sort();
    // A new file must be added here and validated: reduce.wgsl and segment.wgsl are complete
    // modules (validated alone), frames_common.wgsl is included by every kernel template, and
    // the four templates are the frames kernels.
    let mut known: Vec<String> = TEMPLATES.iter().map(|t| t.file.to_string()).collect();
    known.extend(INCLUDES.iter().map(|(f, _)| f.to_string()));
    known.push("reduce.wgsl".into());
    known.sort();
    assert_eq!(files, known);
    assert_eq!(
        files,
        [
            "fitness.wgsl",
            "fitness_gradient.wgsl",
            "frames_common.wgsl",
            "reduce.wgsl",
            "segment.wgsl",
            "violations.wgsl",
            "violations_gradient.wgsl",
        ]
    );
    validate(SEGMENT_WGSL, "segment.wgsl");
    // Each slot is one line of its template, exactly once (the generators fill them, as
    // `fill` checks, so every kernel below proves its slots); a template includes only known
    // files, each once, and slots and includes start their lines.
    for t in TEMPLATES {
        let slots = t.slots();
        let mut unique = slots.clone();
        unique.sort();
        unique.dedup();
        assert_eq!(
            unique.len(),
            slots.len(),
            "{}: a slot twice in {slots:?}",
            t.file
        );
        assert!(slots.contains(&"BODY"), "{}: {slots:?}", t.file);
        for line in t.text.lines().filter(|l| l.trim_start().starts_with("//#")) {
            assert!(line.starts_with("//#"), "{}: indented {line}", t.file);
            if let Some(file) = line.strip_prefix("//#include ") {
                assert!(
                    INCLUDES.iter().any(|(n, _)| *n == file),
                    "{}: {file} is not a shader it may include",
                    t.file
                );
                assert_eq!(t.text.matches(line).count(), 1, "{}: {line}", t.file);
            }
        }
        assert!(
            t.text.contains("//#include frames_common.wgsl"),
            "{}: every kernel shares frames_common.wgsl",
            t.file
        );
    }
    let kernels = kernels();
    for (template, _, src) in &kernels {
        let what = template.file;
        assert!(
            !src.lines().any(|l| l.trim_start().starts_with("//#")),
            "{what}: a template slot was left unfilled"
        );
        validate(src, what);
        // Each kernel is its own template filled, and no other.
        for other in TEMPLATES {
            assert_eq!(
                is_from(src, &other),
                other.file == what,
                "{what} generated from {}?",
                other.file
            );
        }
    }
    // The violations kernels call the functions segment.wgsl defines (ur5 has link pairs).
    for (what, src, call) in [
        ("violations", &kernels[2].2, "segment_distance("),
        ("violation gradient", &kernels[3].2, "closest_st("),
    ] {
        assert!(
            src.contains(&format!("fn {call}")) && src.matches(call).count() > 1,
            "{what}: the self-collision terms need segment.wgsl"
        );
    }
}

/// The entries of a header table: the lines after the comment line `title` up to the first
/// line that is not `//   ENTRY` (an entry) or `//     …` (its continuation); each entry
/// without the `//   `.
fn header_entries<'a>(text: &'a str, title: &str, what: &str) -> Vec<&'a str> {
    let mut lines = text.lines().skip_while(|l| !l.starts_with(title));
    assert!(lines.next().is_some(), "{what}: no `{title}` in its header");
    lines
        .map_while(|l| l.strip_prefix("//   "))
        .filter(|e| !e.starts_with(' '))
        .collect()
}

/// The slots a template's header lists under "Generated per problem by shader::GENERATOR
/// into the slots below:", as (generator, [(slot, the text after it)]).
fn documented_slots<'a>(text: &'a str, what: &str) -> (&'a str, Vec<(&'a str, &'a str)>) {
    let title = "// Generated per problem by shader::";
    let line = text.lines().find(|l| l.starts_with(title));
    let generator = line
        .and_then(|l| l[title.len()..].strip_suffix(" into the slots below:"))
        .unwrap_or_else(|| panic!("{what}: no `{title}… into the slots below:` line"));
    let mut slots = Vec::new();
    for entry in header_entries(text, title, what) {
        let (names, about) = entry.split_once("  ").unwrap_or((entry, ""));
        slots.extend(names.split(", ").map(|n| (n, about.trim_start())));
    }
    (generator, slots)
}

/// A binding as a header's table gives it or as the WGSL declares it: (binding, address
/// space, `name: type` for storage or the struct's name for the uniform).
type Binding = (u32, String, String);

/// The table under "// Bindings (group 0…" in `text` (frames_common.wgsl, reduce.wgsl), and
/// the Rust mirror its uniform row names, if any.
fn documented_bindings(text: &str, what: &str) -> (Vec<Binding>, Option<String>) {
    let mut mirror = None;
    let mut rows = Vec::new();
    for entry in header_entries(text, "// Bindings (group 0", what) {
        let (index, rest) = entry.split_once("  ").unwrap();
        let index: u32 = index
            .parse()
            .unwrap_or_else(|_| panic!("{what}: row {entry}"));
        let space = [
            "uniform, dynamic offset",
            "storage, read_write",
            "storage, read",
        ]
        .into_iter()
        .find(|s| rest.starts_with(s))
        .unwrap_or_else(|| panic!("{what}: binding {index}: no address space in {entry}"));
        let mut words = rest[space.len()..].split_whitespace();
        let decl = if space.starts_with("uniform") {
            let ty = words.next().unwrap().to_string();
            let m = rest.split_once("(Rust mirror: gpu::shader::");
            mirror = m.map(|(_, m)| m.trim_end_matches(')').to_string());
            ty
        } else {
            format!("{} {}", words.next().unwrap(), words.next().unwrap())
        };
        let space = space.trim_end_matches(", dynamic offset").to_string();
        rows.push((index, space, decl));
    }
    (rows, mirror)
}

/// The `@group(0) @binding(N) var<SPACE> NAME: TYPE;` declarations of `text`, as [`Binding`]s.
fn declared_bindings(text: &str) -> Vec<Binding> {
    text.lines()
        .filter_map(|l| l.strip_prefix("@group(0) @binding("))
        .map(|l| {
            let (index, rest) = l.split_once(") var<").unwrap();
            let (space, rest) = rest.split_once("> ").unwrap();
            let (name, ty) = rest.trim_end_matches(';').split_once(": ").unwrap();
            let decl = if space == "uniform" {
                ty.to_string()
            } else {
                format!("{name}: {ty}")
            };
            (index.parse().unwrap(), space.to_string(), decl)
        })
        .collect()
}

/// Each binding table in a header is the shader's declarations, and the uniform's Rust mirror
/// is the struct named there, of the WGSL struct's size (`module`: the shader validated).
fn check_bindings(text: &str, module: &naga::Module, what: &str) -> Vec<Binding> {
    let (rows, mirror) = documented_bindings(text, what);
    let declared = declared_bindings(text);
    assert_eq!(
        rows, declared,
        "{what}: its header's bindings vs its declarations"
    );
    let (_, _, uniform) = declared
        .iter()
        .find(|(_, space, _)| space == "uniform")
        .unwrap_or_else(|| panic!("{what}: no uniform"));
    let size = match mirror.as_deref() {
        Some("FrameParams") => std::mem::size_of::<FrameParams>(),
        Some("ReduceParams") => std::mem::size_of::<ReduceParams>(),
        other => panic!("{what}: the uniform's Rust mirror is {other:?}, not a shader:: struct"),
    };
    assert_eq!(struct_size(module, uniform), size, "{what}: {mirror:?}");
    declared
}

/// Contract: what each shader's header says is what the code does — not a copy of the text
/// compared with itself, but the header's tables against the WGSL and the Rust around it:
/// the slots a template lists are its slots (and a slot described "as in" another template is
/// one of that template's too), the generator it names is the one whose kernel is made from
/// it, the binding tables of frames_common.wgsl and reduce.wgsl are their `@binding`
/// declarations with the uniform's Rust mirror of the WGSL struct's size, and the bindings a
/// kernel template describes are frames_common.wgsl's by number and name.
#[test]
fn every_shader_header_matches_its_slots_generator_and_bindings() {
    let kernels = kernels();
    let shared = check_bindings(
        FRAMES_COMMON_WGSL,
        &validate(&kernels[0].2, "fitness"),
        "frames_common.wgsl",
    );
    check_bindings(
        REDUCE_WGSL,
        &validate(REDUCE_WGSL, "reduce.wgsl"),
        "reduce.wgsl",
    );
    for (template, generator, _) in &kernels {
        let what = template.file;
        let (named, slots) = documented_slots(template.text, what);
        assert_eq!(named, *generator, "{what}: the generator its header names");
        let mut listed: Vec<&str> = slots.iter().map(|(n, _)| *n).collect();
        listed.sort();
        let mut actual = template.slots();
        actual.sort();
        assert_eq!(
            listed, actual,
            "{what}: the slots its header lists vs its slots"
        );
        for (slot, about) in &slots {
            if let Some(other) = about.strip_prefix("as in ") {
                let other = TEMPLATES
                    .iter()
                    .find(|t| t.file == other)
                    .unwrap_or_else(|| panic!("{what}: {slot} as in {other}, not a template"));
                assert!(
                    other.slots().contains(slot),
                    "{what}: {slot} is not in {}",
                    other.file
                );
            }
        }
        // "Bindings: as in frames_common.wgsl, with" rows `N  name  what it holds`, or
        // "Bindings: those of OTHER." for a template whose rows those are.
        let line = template
            .text
            .lines()
            .find(|l| l.starts_with("// Bindings: "))
            .unwrap_or_else(|| panic!("{what}: no `// Bindings: ` line"));
        if let Some(other) = line.strip_prefix("// Bindings: those of ") {
            let other = other.trim_end_matches('.');
            let other = TEMPLATES.iter().find(|t| t.file == other);
            let other = other.unwrap_or_else(|| panic!("{what}: {line}: not a template"));
            assert!(
                other
                    .text
                    .contains("// Bindings: as in frames_common.wgsl, with"),
                "{what}: {line}, which has no rows"
            );
            continue;
        }
        assert_eq!(
            line, "// Bindings: as in frames_common.wgsl, with",
            "{what}"
        );
        let rows = header_entries(template.text, "// Bindings: ", what);
        assert!(!rows.is_empty(), "{what}: no binding rows");
        for row in rows {
            let (index, rest) = row.split_once("  ").unwrap();
            let index: u32 = index
                .parse()
                .unwrap_or_else(|_| panic!("{what}: row {row}"));
            let name = rest
                .split_whitespace()
                .next()
                .unwrap()
                .trim_end_matches(':');
            let (_, _, decl) = shared
                .iter()
                .find(|(i, _, _)| *i == index)
                .unwrap_or_else(|| panic!("{what}: binding {index} is not in frames_common.wgsl"));
            assert!(
                decl.starts_with(&format!("{name}: ")),
                "{what}: binding {index} is `{name}`, frames_common.wgsl declares `{decl}`"
            );
        }
    }
}

/// The free mapping's kernels (§15: θ̂ read from the genome, ∇f written per frame) validate for
/// every fitness it accepts, K and W placement, on both robots.
#[test]
fn generated_free_mapping_kernels_are_valid() {
    use mocap_retarget::fitness::Mapping;
    let mut count = 0;
    for robot in [
        Robot::preset("ur5").unwrap(),
        common::seven_dof("ur5-thesis"),
    ] {
        for kind in [
            FitnessKind::Ejdm,
            FitnessKind::Bcdm,
            FitnessKind::Euclidean,
            FitnessKind::BcdmEuclidean,
        ] {
            let fp = FitnessParams {
                kind,
                velocity: VelocityMode::Kinematic,
                ..Default::default()
            };
            let pr = synthetic(robot.clone(), 5, AngleMode::Z, fp)
                .with_mapping(Mapping::Free)
                .unwrap();
            for w_in_workgroup in [true, false] {
                for individuals in [1, 4] {
                    let cfg = KernelConfig {
                        workgroup_frames: 64,
                        individuals,
                        w_in_workgroup,
                    };
                    let what = format!("free {} {kind:?} {cfg:?}", robot.name);
                    let src = frames_kernel(&pr, &cfg);
                    assert!(src.contains("tc * M + 0u"), "{what}: θ̂ not from the genome");
                    validate(&src, &what);
                    if individuals == 1 {
                        let src = gradient_kernel(&pr, &cfg);
                        assert!(src.contains("t * M + m"), "{what}: ∇f not per frame");
                        validate(&src, &format!("{what} gradient"));
                    }
                    count += 1;
                }
            }
        }
    }
    assert_eq!(count, 2 * 4 * 2 * 2);
}
