//! `bevloc profile`: tract's time per operator for each graph of a bundle, on its golden
//! sample, one graph after another on one thread. It ranks where the time goes; the criterion
//! bench gives the latency to quote (with the head's map branch on the second core).

use anyhow::Context;
use bevloc_infer::{Golden, GraphProfile, ProfileBy, profile_bundle};

use crate::args::{DEFAULT_MODEL, ProfileArgs};
use crate::inputs::BadInput;
use crate::session::{open_bundle, tree_path};

pub fn run(args: &ProfileArgs) -> anyhow::Result<()> {
    if args.runs == 0 {
        return Err(BadInput("--runs must be at least 1".into()).into());
    }
    let dir = args
        .model
        .clone()
        .unwrap_or_else(|| tree_path(DEFAULT_MODEL));
    let mut bundle = open_bundle(&dir)?;
    if args.tract_decoder {
        bundle.head.native = None;
    }
    let golden = Golden::open(&bundle)?;
    let by = if args.nodes {
        ProfileBy::Node
    } else {
        ProfileBy::Operator
    };
    let profiles = profile_bundle(&bundle, &golden, by, 3, args.runs)
        .with_context(|| format!("profiling {}", dir.display()))?;
    println!(
        "# {} ({}), one thread, mean of {} runs, correlation in {}\n",
        dir.display(),
        bundle.manifest.variant,
        args.runs,
        if bundle.head.native.is_some() {
            "Rust"
        } else {
            "tract"
        }
    );
    for p in &profiles {
        print_table(p, args.top);
    }
    Ok(())
}

fn print_table(p: &GraphProfile, top: usize) {
    let summed: f64 = p.ops.iter().map(|o| o.ms).sum();
    println!("## {}: {:.2} ms per run\n", p.graph, p.run_ms);
    println!("| operator | nodes | ms | share |");
    println!("|---|---:|---:|---:|");
    for o in p.ops.iter().take(top) {
        println!(
            "| {} | {} | {:.3} | {:.1}% |",
            o.op,
            o.nodes,
            o.ms,
            100.0 * o.ms / summed.max(f64::MIN_POSITIVE)
        );
    }
    let rest = &p.ops[top.min(p.ops.len())..];
    if !rest.is_empty() {
        let ms: f64 = rest.iter().map(|o| o.ms).sum();
        let nodes: usize = rest.iter().map(|o| o.nodes).sum();
        println!(
            "| {} others | {} | {:.3} | {:.1}% |",
            rest.len(),
            nodes,
            ms,
            100.0 * ms / summed.max(f64::MIN_POSITIVE)
        );
    }
    println!();
}
