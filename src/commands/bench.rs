//! `bench` and `devices`: timing the backends ([`mocap_retarget::bench`]) and listing adapters.

use super::*;

use mocap_retarget::bench::{bench as run_bench, BenchOptions};

pub(crate) fn bench(args: &BenchArgs) -> Result<()> {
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
