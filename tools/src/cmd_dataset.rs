//! `bevloc-host dataset`: write training shards with a progress bar.

use std::time::Instant;

use anyhow::Context;
use std::sync::Arc;

use bevloc_calib::Rig;
use bevloc_sim::dataset::{
    DatasetError, DatasetOptions, InputFile, Place, PlacesSource, Progress, SampleSource, SimSource,
};
use bevloc_sim::{WritePlan, write_dataset};
use indicatif::{ProgressBar, ProgressStyle};

use crate::cli::DatasetArgs;
use bevloc_board::inputs::{BadInput, load_map, load_rig};

/// An indicatif bar on stderr (drawn only when stderr is a terminal).
struct Bar(ProgressBar);

impl Progress for Bar {
    fn begin(&self, total: u64) {
        self.0.set_length(total);
    }
    fn skipped(&self, n: u64) {
        self.0.inc(n);
    }
    fn sample_done(&self) {
        self.0.inc(1);
    }
}

/// Builds the sample source from the arguments and writes the dataset.
pub fn run(args: &DatasetArgs) -> anyhow::Result<()> {
    if args.count == 0 {
        return Err(BadInput("--count must be at least 1".into()).into());
    }
    if args.shard_size == 0 {
        return Err(BadInput("--shard-size must be at least 1".into()).into());
    }
    if let Some(threads) = args.threads {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build_global()
            .context("cannot start the worker threads")?;
    }
    let (rig, rig_path) = load_rig(args.rig.rig.as_deref())?;
    let rig_file = InputFile::from_path(&rig.name, &rig_path)?;
    let options = DatasetOptions {
        seed: args.seed,
        split: args.split,
        perturbations: args.perturbations,
        native: args.native,
        ..DatasetOptions::default()
    };
    // DatasetError says its kind: a rig the preprocessing does not fit, a split without lanes,
    // a bad option or a town seed without a valid map is input (exit 2).
    let source = source(args, &rig, rig_file, options).context("cannot set up the dataset")?;
    let plan = WritePlan {
        count: args.count,
        shard_size: args.shard_size,
    };

    let bar = ProgressBar::new(args.count).with_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len} samples, {per_sec}, eta {eta}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let start = Instant::now();
    let report = write_dataset(source.as_ref(), plan, &args.out, &Bar(bar.clone()))?;
    bar.finish_and_clear();
    let secs = start.elapsed().as_secs_f64();
    let i = &report.index;
    for why in &report.redone {
        eprintln!("rewrote a shard found on disk: {why}");
    }
    log::info!(
        "{}: {} samples (K={} stored perturbations) in {} shards ({} written, {} kept); made {} \
         samples in {:.1} s",
        args.out.display(),
        i.count,
        i.meta.layout.perturbations,
        i.shards.len(),
        report.written_shards,
        report.skipped_shards,
        report.written_samples,
        secs,
    );
    let run = &i.run;
    if run.samples_made > 0 {
        let cpu = run
            .cpu_s_per_sample
            .map_or_else(|| "n/a".to_string(), |c| format!("{c:.3}"));
        let st = &run.stage_s_per_sample;
        eprintln!(
            "throughput: {:.2} samples/s on {} threads, {cpu} CPU s/sample (render {:.3}, \
             images {:.3}, bev_truth {:.3}, margin map {:.3}, stored perturbations {:.3})",
            run.samples_per_s,
            run.threads,
            st.render,
            st.images,
            st.bev_truth,
            st.margin_map,
            st.perturbations
        );
    }
    eprintln!(
        "size: {:.0} bytes/sample, {:.2} GB per 100,000 samples",
        run.bytes_per_sample,
        run.bytes_per_sample * 1e5 / 1e9
    );
    eprintln!(
        "longitudinal cue in range of the true pose: {:.3} of {} samples",
        i.cue_fraction_true, i.count
    );
    if i.pairs > 0 {
        eprintln!(
            "longitudinal cue in range: {:.3} of {} stored (sample, perturbation) pairs",
            i.cue_fraction, i.pairs
        );
    }
    Ok(())
}

/// One map as one [`SimSource`]; several maps and/or towns as a [`PlacesSource`].
fn source(
    args: &DatasetArgs,
    rig: &Rig,
    rig_file: InputFile,
    options: DatasetOptions,
) -> Result<Box<dyn SampleSource>, DatasetError> {
    let mut places = Vec::new();
    for path in &args.map {
        let map = load_map(path).map_err(|e| DatasetError::Place {
            place: path.display().to_string(),
            message: format!("{e:#}"),
        })?;
        let file = InputFile::from_path(&map.name, path)?;
        places.push(Place::Map {
            map: Arc::new(map),
            file,
        });
    }
    if let Some(towns) = args.towns {
        places.extend(Place::towns(towns.into(), args.places, args.town_cues));
    }
    if let ([Place::Map { map, file }], None) = (places.as_slice(), args.towns) {
        return Ok(Box::new(SimSource::new(
            map,
            rig,
            file.clone(),
            rig_file,
            options,
        )?));
    }
    let n = places.len().max(1) as u64;
    let per_place = args.per_place.unwrap_or(args.count.div_ceil(n));
    Ok(Box::new(PlacesSource::new(
        places, per_place, rig, rig_file, options,
    )?))
}
