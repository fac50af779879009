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
    Template, FITNESS, FITNESS_GRADIENT, INCLUDES, REDUCE_WGSL, SEGMENT_WGSL, TEMPLATES,
    VIOLATIONS, VIOLATIONS_GRADIENT,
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
    // The constants' texts are the files on disk (the table above is not a stale copy).
    for t in TEMPLATES {
        let disk = std::fs::read_to_string(format!("{dir}/{}", t.file)).unwrap();
        assert_eq!(disk, t.text, "{}", t.file);
    }
    for (file, text) in INCLUDES {
        let disk = std::fs::read_to_string(format!("{dir}/{file}")).unwrap();
        assert_eq!(disk, text, "{file}");
    }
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
    let kernels = [
        (FITNESS, frames_kernel(&p, &cfg)),
        (FITNESS_GRADIENT, gradient_kernel(&p, &cfg)),
        (VIOLATIONS, violations_kernel(&p, &cfg)),
        (VIOLATIONS_GRADIENT, violation_gradient_kernel(&p, &cfg)),
    ];
    for (template, src) in &kernels {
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
        ("violations", &kernels[2].1, "segment_distance("),
        ("violation gradient", &kernels[3].1, "closest_st("),
    ] {
        assert!(
            src.contains(&format!("fn {call}")) && src.matches(call).count() > 1,
            "{what}: the self-collision terms need segment.wgsl"
        );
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
