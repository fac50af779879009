mod common;
use common::{problem, random_genomes};
use mocap_retarget::backend::gpu::{Gpu, GpuDevice, GpuOptions};
use mocap_retarget::backend::{cpu::Cpu, Evaluator};
use mocap_retarget::fitness::{FitnessKind, FitnessParams, VelocityMode};
use mocap_retarget::mocap::FeatureOptions;
#[test]
fn timing() {
    let dev = GpuDevice::best().unwrap();
    for vel in [VelocityMode::Weighted, VelocityMode::Kinematic] {
        let pr = problem(
            "HDM_mm_01-02_03_120.c3d",
            "full28",
            FitnessParams {
                kind: FitnessKind::Ejdm,
                velocity: vel,
                ..Default::default()
            },
            FeatureOptions::default(),
        );
        let p = 300;
        let g = random_genomes(p, pr.genes(), 3, -2.0, 2.0);
        let mut out = vec![0.0; p];
        let mut cpu = Cpu::new(&pr).unwrap();
        cpu.evaluate(&g, &mut out).unwrap();
        let t = std::time::Instant::now();
        for _ in 0..3 {
            cpu.evaluate(&g, &mut out).unwrap();
        }
        eprintln!(
            "{vel:?} cpu: {:.1} ms",
            t.elapsed().as_secs_f64() / 3.0 * 1e3
        );
        for (k, wg) in [(1, 64), (2, 64), (4, 64), (4, 128), (8, 64), (4, 32)] {
            let t0 = std::time::Instant::now();
            let mut gpu = Gpu::with_device(
                &pr,
                dev.clone(),
                GpuOptions {
                    individuals_per_invocation: k,
                    workgroup_frames: wg,
                    ..Default::default()
                },
            )
            .unwrap();
            gpu.evaluate(&g, &mut out).unwrap();
            let build = t0.elapsed().as_secs_f64();
            let t = std::time::Instant::now();
            for _ in 0..3 {
                gpu.evaluate(&g, &mut out).unwrap();
            }
            eprintln!(
                "{vel:?} K={k} WG={wg}: {:.1} ms per eval (build+first {:.2} s)",
                t.elapsed().as_secs_f64() / 3.0 * 1e3,
                build
            );
        }
    }
}
#[test]
fn dump() {
    use mocap_retarget::backend::gpu::shader::{frames_kernel, KernelConfig};
    let pr = problem(
        "85_02.c3d",
        "arm8",
        FitnessParams {
            kind: FitnessKind::EjdmJl,
            velocity: VelocityMode::Kinematic,
            ..Default::default()
        },
        FeatureOptions::default(),
    );
    std::fs::write(
        "/tmp/frames_gen.wgsl",
        frames_kernel(
            &pr,
            &KernelConfig {
                workgroup_frames: 64,
                individuals: 2,
                w_in_workgroup: true,
            },
        ),
    )
    .unwrap();
}
