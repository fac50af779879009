//! `bench` and `devices`: timing the backends ([`mocap_retarget::bench`]) and listing adapters.

use super::*;

use mocap_retarget::bench::{bench as run_bench, BenchOptions};

pub(crate) fn bench(args: &BenchArgs) -> Result<()> {
    if let Some(dir) = &args.live {
        return bench_live(
            dir,
            args.motion.as_deref(),
            args.rate,
            args.reps.max(1),
            args.live_seconds,
        );
    }
    if let Some(input) = &args.retime {
        return bench_retime(input, args.rate, args.reps.max(1));
    }
    let backends = comma_list(&args.backends)
        .into_iter()
        .map(|n| BackendKind::parse(n).map_err(|e| anyhow::anyhow!("--backends: {e}")))
        .collect::<Result<Vec<_>>>()?;
    let report = run_bench(&BenchOptions {
        backends,
        robots: comma_list(&args.robots)
            .into_iter()
            .map(String::from)
            .collect(),
        pop: args.pop,
        frames: args.frames,
        motion: args.motion.clone(),
        markers: args.markers.clone(),
        fitness: args.fitness,
        velocity: args.velocity,
        reps: args.reps,
        ref_budget: args.ref_budget,
    })?;
    if args.json {
        return stdout(&format!("{}\n", serde_json::to_string_pretty(&report)?));
    }
    print!("{}", report.table(args.reps));
    Ok(())
}

/// `bench --retime`: the cost of §14's retiming of one trajectory (medians of `reps` after a
/// warm-up): TOPP-RA's grid law alone, the second-order `follow` (the robot without jmax) and
/// the jerk-limited one, each with its sampling and checks at `rate` Hz.
fn bench_retime(input: &std::path::Path, rate: f64, reps: usize) -> Result<()> {
    use mocap_retarget::export::{
        self, retime::topp_ra, Ending, Limits, PathSpline, RetimeOptions,
    };
    let t = mocap_retarget::results::TrajectoryInput::resolve(input, None)?;
    let (robot, angles, fps) = (&t.robot, &t.traj.angles, t.traj.fps());
    let mut second = robot.clone();
    for j in &mut second.joints {
        j.jmax = None;
    }
    let opts = RetimeOptions {
        mode: mocap_retarget::export::Retime::Follow,
        rate_hz: rate,
        margin: 1.0,
        floor: t.floor(),
        ending: Ending::Exact,
    };
    let path = PathSpline::new(angles, robot.dof(), fps)?;
    let limits = Limits {
        vmax: robot.joints.iter().map(|j| j.vmax).collect(),
        amax: robot.joints.iter().map(|j| j.amax).collect(),
        sd_max: 1.0,
        jmax: vec![None; robot.dof()],
        jerk_scale: Vec::new(),
        jerk_spread: 0,
    };
    // Median wall time (ms) of `f` over `reps` calls after one warm-up, and its last value.
    fn time<T>(reps: usize, mut f: impl FnMut() -> Result<T>) -> Result<(f64, T)> {
        let mut last = f()?;
        let mut ms = Vec::with_capacity(reps);
        for _ in 0..reps {
            let started = std::time::Instant::now();
            last = f()?;
            ms.push(1e3 * started.elapsed().as_secs_f64());
        }
        ms.sort_by(f64::total_cmp);
        Ok((ms[ms.len() / 2], last))
    }
    let (grid_ms, _) = time(reps, || {
        Ok(topp_ra(&path, &limits, export::GRID_PER_FRAME)?)
    })?;
    let (second_ms, plain) = time(reps, || Ok(export::retime(&second, angles, fps, &opts)?))?;
    let (jerk_ms, limited) = time(reps, || Ok(export::retime(robot, angles, fps, &opts)?))?;
    let frames = angles.len() / robot.dof();
    let (d2, dj) = (plain.report.robot_s, limited.report.robot_s);
    println!(
        "retime follow of {frames} frames on {} at {rate} Hz (medians of {reps}): TOPP-RA alone \
         {grid_ms:.1} ms; second-order follow {second_ms:.1} ms ({d2:.2} s); jerk-limited \
         follow {jerk_ms:.1} ms ({dj:.2} s, ×{:.4} the second-order duration; cost ×{:.2})",
        robot.name,
        dj / d2,
        jerk_ms / second_ms
    );
    println!("{}", limited.report.samples_line());
    Ok(())
}

/// The non-empty, trimmed items of a comma-separated option.
fn comma_list(s: &str) -> Vec<&str> {
    s.split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .collect()
}

pub(crate) fn devices(as_json: bool) -> Result<()> {
    let list = backend::gpu::list_adapters();
    if as_json {
        let doc = mocap_retarget::results::DevicesReport { adapters: list };
        return stdout(&format!("{}\n", serde_json::to_string_pretty(&doc)?));
    }
    if list.is_empty() {
        println!("no wgpu adapter found (install a Vulkan driver, e.g. mesa-vulkan-drivers for the software one)");
        return Ok(());
    }
    for a in &list {
        println!("{a}");
    }
    match list.iter().find(|a| a.hardware) {
        Some(a) => println!("--backend auto uses: gpu on {}", a.name),
        None => println!("--backend auto uses: cpu (no hardware GPU; `--backend gpu` runs on the software adapter)"),
    }
    Ok(())
}
