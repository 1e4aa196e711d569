//! The `vrprops` command-line tool: it parses, calls a stage of the library and prints. Every
//! stage is `vrprops::stages::<stage>::run` with the stage's `Settings`, which are also the
//! `[section]` of `vrprops build`'s configuration.

mod cli;

use anyhow::{bail, Context, Result};
use cli::args::*;
use vrprops::capture::SourceSpec;
use vrprops::mesh;
use vrprops::stages::{self, BuildConfig, BuildRequest};

fn dataset_config(path: Option<&std::path::Path>) -> Result<vrprops::dataset::DatasetConfig> {
    Ok(match path {
        Some(p) => vrprops::dataset::DatasetConfig::from_toml(p)?,
        None => Default::default(),
    })
}

fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Info { mesh, read, json } => {
            let report = mesh::MeshReport::of(&read.load(&mesh)?);
            if json {
                println!("{}", serde_json::to_string_pretty(&report)?);
            } else {
                print!("{}\n{}", mesh.display(), report.to_text());
            }
        }
        Command::Import {
            mesh,
            output,
            settings,
        } => {
            let r = stages::import::run(&mesh, &output, &settings)?;
            for w in &r.warnings {
                eprintln!("warning: {w}");
            }
            eprintln!(
                "wrote {} ({} positions, {} triangles)",
                output.display(),
                r.vertices,
                r.triangles
            );
        }
        Command::Simulate(a) => simulate_cmd(*a)?,
        Command::Align {
            set,
            mesh,
            source,
            target,
            output,
            settings,
            read,
        } => match (set, source, target) {
            (Some(set), _, _) => {
                let m =
                    read.load(&mesh.context("set mode needs --mesh (the prop mesh of the set)")?)?;
                let r = stages::align::run(&m, &set, &output, &settings, &mut |_| {})?;
                eprintln!(
                    "wrote {} ({} samples aligned in {:.2} s; mean RMS to the reference {:.3} mm)",
                    output.display(),
                    r.samples,
                    r.seconds,
                    1000.0 * r.mean_rms_m
                );
            }
            (None, Some(source), Some(target)) => {
                let r =
                    stages::align::run_pair(&source, &target, &output, &settings, &read.options())?;
                eprintln!(
                    "wrote {} (rotation {:.2} deg, RMS {:.3} mm, {} iterations, fitness {:.3})",
                    output.display(),
                    r.rotation_degrees,
                    1000.0 * r.rms_m,
                    r.iterations,
                    r.fitness
                );
            }
            _ => bail!(
                "give a deformation set (SET --mesh MESH) or two meshes (--source A --target B)"
            ),
        },
        Command::Blendshapes {
            aligned,
            mesh,
            from_gltf,
            output,
            settings,
            seed,
            read,
        } => match (from_gltf, aligned, mesh) {
            (Some(rig), _, _) => {
                let r = stages::blendshapes::from_rig(&rig, &output, &read.options())?;
                eprintln!(
                    "wrote {} (artist rig with {} morph targets: {})",
                    output.display(),
                    r.target_names.len(),
                    r.target_names.join(", ")
                );
            }
            (None, Some(aligned), Some(mesh)) => {
                let r = stages::blendshapes::run(
                    &read.load(&mesh)?,
                    &aligned,
                    &output,
                    &settings,
                    seed,
                )?;
                let rms = r.reconstruction_rms_m;
                eprintln!("wrote {} ({} components keep {:.1}% of the variance; reconstruction RMS train {:.3} mm, held-out {:.3} mm, {:.0} MB working set)", output.display(), r.components, 100.0 * r.variance_kept, 1000.0 * rms.train, 1000.0 * rms.held_out.unwrap_or(f64::NAN), r.working_bytes as f64 / 1e6);
            }
            _ => bail!("give ALIGNED --mesh MESH, or --from-gltf RIG"),
        },
        Command::Render(a) => eprintln!("{}", a.run()?),
        Command::Palette(a) => println!("{}", serde_json::to_string(&a.run()?)?),
        Command::Preprocess(a) => println!("{}", a.run()?),
        Command::Dataset { action, args } => dataset_cmd(action, *args)?,
        Command::Train(a) => train_cmd(*a)?,
        Command::Package {
            model,
            run,
            config,
            name,
            output,
        } => {
            let cfg = match &config {
                Some(p) => BuildConfig::from_toml(p)?,
                None => BuildConfig::default(),
            };
            let name = name.unwrap_or_else(|| stages::package::name_of(&output));
            let m = stages::package::run(&model, &run, &cfg.dataset, &name, &output, &cfg.track)?;
            eprintln!(
                "wrote {} ('{}': {} components, {} outputs, input {}x{})",
                output.display(),
                m.name,
                m.layout.components,
                m.layout.len(),
                m.input_size,
                m.input_size
            );
        }
        Command::Track(a) => track_cmd(*a)?,
        Command::Build(a) => build_cmd(*a)?,
        Command::Eval(a) => eval_cmd(*a)?,
        Command::Demo(a) => demo_cmd(*a)?,
        Command::Record {
            prop,
            source,
            frames,
            output,
        } => {
            let prop = vrprops::prop::load(&prop)?;
            let mut src = source.spec()?.open(&prop.mesh, &prop.dataset_config())?;
            let n = vrprops::capture::images::record(src.as_mut(), frames, &output)?;
            eprintln!(
                "wrote {n} frames of {} to {}",
                src.describe(),
                output.display()
            );
        }
        Command::DemoObject { object, output } => {
            let d = match object {
                DemoName::Box => mesh::demo::DemoObject::Box,
                DemoName::Sponge => mesh::demo::DemoObject::Sponge,
            };
            if output.extension().is_none() {
                bail!("'{}' has no extension; use .glb or .ply", output.display());
            }
            let m = d.mesh();
            mesh::save(&m, &output)?;
            eprintln!(
                "wrote {} ({}: {} positions, {} triangles)",
                output.display(),
                d.name(),
                m.positions.len(),
                m.triangles.len()
            );
        }
    }
    Ok(())
}

fn simulate_cmd(a: SimulateArgs) -> Result<()> {
    a.run.init()?;
    let m = a.read.load(&a.mesh)?;
    if let Some(scenario) = &a.scenario {
        let r = stages::simulate::run_scenario(
            &m,
            &a.mesh,
            scenario,
            &a.output,
            a.resolution_given.then_some(a.settings.resolution),
            a.preview.as_deref(),
        )?;
        for w in &r.warnings {
            eprintln!("warning: {w}");
        }
        let s = &r.samples[0];
        eprintln!("wrote {} ({} elements, {} Newton / {} CG iterations, max displacement {:.2} mm, {:.2} s)", a.output.display(), r.grid.elements, s.stats.newton_iterations, s.stats.cg_iterations, 1000.0 * s.max_displacement_m, s.seconds);
        return Ok(());
    }
    let (bar, mut sink) = a.run.sink()?;
    let r = stages::simulate::run(&m, &a.settings, a.seed, &a.output, a.resume, &mut sink)?;
    bar.finish_and_clear();
    if let Some(dir) = &a.preview {
        stages::simulate::write_previews(&m, &a.output, dir, a.preview_count)?;
    }
    let p = r.relative_max_displacement_percentiles;
    eprintln!("wrote {} ({} samples, {} failed draws skipped, {} elements, {:.1} samples/s); max displacement / diagonal: min {:.3}, p10 {:.3}, median {:.3}, p90 {:.3}, max {:.3}", a.output.display(), r.config.count, r.failed, r.grid.elements, r.samples_per_second, p[0], p[1], p[2], p[3], p[4]);
    Ok(())
}

fn dataset_cmd(action: Option<DatasetAction>, a: DatasetArgs) -> Result<()> {
    if let Some(DatasetAction::Merge { parts, output }) = action {
        let m = vrprops::dataset::merge(&parts, &output)?;
        eprintln!(
            "merged {} shards into {} ({} samples)",
            parts.len(),
            output.display(),
            m.count
        );
        return Ok(());
    }
    let (Some(model), Some(output)) = (&a.model, &a.output) else {
        bail!("give the MODEL and -o DIR (or `dataset merge PARTS.. -o DIR`)");
    };
    a.run.init()?;
    let job = stages::dataset::Job {
        count: a.count,
        seed: a.seed,
        shard: a
            .shard
            .as_deref()
            .map(vrprops::dataset::Shard::parse)
            .transpose()?,
        resume: a.resume,
        preview: a.preview,
    };
    let (bar, mut sink) = a.run.sink()?;
    let cfg = dataset_config(a.config.as_deref())?;
    let (r, names) = stages::dataset::run(&a.read.load(model)?, output, &cfg, &job, &mut sink)?;
    bar.finish_and_clear();
    eprintln!(
        "wrote {} ({} samples, {} resumed, {:.1} samples/s, {} parameters)",
        output.display(),
        r.samples,
        r.resumed,
        r.samples_per_second,
        names.len()
    );
    println!("{}", serde_json::to_string(&r)?);
    Ok(())
}

fn train_cmd(a: TrainArgs) -> Result<()> {
    a.run.init()?;
    let input = match (&a.dataset, &a.online) {
        (Some(d), None) => stages::train::Input::Offline(d.clone()),
        (None, Some(m)) => stages::train::Input::Online {
            model: m.clone(),
            dataset: Box::new(dataset_config(a.dataset_config.as_deref())?),
        },
        _ => bail!("give --dataset DIR or --online MODEL.glb"),
    };
    let job = stages::train::Job {
        #[cfg(feature = "train")]
        config: stages::train::config(&a.settings, &a.overrides, a.seed)?,
        test_samples: a.settings.test_samples,
        depth_fit: a.depth_fit == OnOff::On,
        resume: a.resume,
        init: a.init.as_deref(),
        device: a.settings.device,
    };
    let (bar, mut sink) = a.run.sink()?;
    let r = stages::train::run(&input, &a.output, &job, &mut sink)?;
    bar.finish_and_clear();
    eprintln!(
        "wrote {} (best epoch {}, stopped: {})",
        a.output.join("model.onnx").display(),
        r.best_epoch,
        r.stopped
    );
    if let Some(m) = &r.test {
        eprintln!("test set ({} fresh samples, seed {}, ONNX Runtime): MSE per standardised parameter {:.4}, rotation median {:.2} deg (p90 {:.2}), {:.2} ms per prediction", m.samples, m.seed, m.mse_per_param, m.rotation_median_deg, m.rotation_p90_deg, m.predict_ms);
        if let Some(f) = &m.depth_fit {
            eprintln!("test set with the depth fit: MSE per standardised parameter {:.4}, rotation median {:.2} deg (p90 {:.2}), position median {:.2} mm, {:.1} ms per fit", f.mse_per_param, f.rotation_median_deg, f.rotation_p90_deg, f.position_median_mm, f.fit_ms);
        }
        println!("{}", serde_json::to_string(m)?);
    }
    Ok(())
}

fn build_cmd(a: BuildArgs) -> Result<()> {
    let mut cfg = match &a.config {
        Some(p) => BuildConfig::from_toml(p)?,
        None => BuildConfig::default(),
    };
    cfg.kind = a.kind.unwrap_or(cfg.kind);
    cfg.train.preset = a.preset.unwrap_or(cfg.train.preset);
    cfg.train.device = a.device.unwrap_or(cfg.train.device);
    cfg.simulate.young_pa = a.young.unwrap_or(cfg.simulate.young_pa);
    cfg.seed = a.seed.unwrap_or(cfg.seed);
    cfg.import.scale = a.scale.unwrap_or(cfg.import.scale);
    cfg.train.time_limit_min = a.time_limit_min.or(cfg.train.time_limit_min);
    cfg.name = a.name.or(cfg.name);
    if a.print_config {
        print!("{}", cfg.to_toml());
        return Ok(());
    }
    let (Some(mesh), Some(output)) = (a.mesh, a.output) else {
        bail!("give the MESH and -o NAME.vrprop (or --print-config)");
    };
    a.run.init()?;
    let req = BuildRequest {
        mesh,
        output,
        work: a.work,
        config: cfg,
    };
    let (bar, mut sink) = a.run.sink()?;
    let r = stages::build(&req, &mut sink);
    bar.finish_and_clear();
    let r = r?;
    eprintln!("wrote {} ({})", r.prop.display(), stage_list(&r));
    Ok(())
}

fn stage_list(r: &stages::BuildReport) -> String {
    let ran: Vec<String> = r
        .stages
        .iter()
        .map(|s| match s.skipped {
            true => format!("{} (kept)", s.stage),
            false => format!("{} {:.0} s", s.stage, s.seconds),
        })
        .collect();
    ran.join(", ")
}

fn eval_cmd(a: EvalArgs) -> Result<()> {
    let prop =
        vrprops::prop::load(&a.prop).with_context(|| format!("loading {}", a.prop.display()))?;
    let out = a.output.unwrap_or_else(|| a.prop.join("report"));
    let opt = vrprops::report::EvalOptions {
        count: a.count,
        frames: a.frames.unwrap_or(a.count as u64),
        seed: a.seed,
        every: a.every,
        threads: a.threads,
        images: a.images,
        // The prop's settings (prop.json `track`: correspondence, point budget), on or off here.
        depth_fit: (a.depth_fit == OnOff::On).then(|| {
            vrprops::track::refine::RefineOptions::default().with_settings(&prop.manifest.track)
        }),
        scenes: a.scene,
        away: a.away,
        // The build's default work folder, when the prop was built here.
        deformations: Some(vrprops::stages::default_work_dir(&a.prop).join("simulate.json"))
            .filter(|p| p.is_file()),
    };
    let r = vrprops::report::evaluate(std::sync::Arc::new(prop), &opt, &out, &mut |_, _| {})?;
    r.to_lines().iter().for_each(|l| eprintln!("{l}"));
    println!(
        "{}",
        serde_json::json!({"prop": r.prop, "test": r.test, "tracking": r.tracking})
    );
    eprintln!("wrote {}", out.join("eval.json").display());
    Ok(())
}

fn demo_cmd(a: DemoArgs) -> Result<()> {
    let t0 = std::time::Instant::now();
    let opt = vrprops::report::demo::DemoOptions {
        output: a.output.clone(),
        config: match &a.config {
            Some(p) => BuildConfig::from_toml(p)?,
            None => BuildConfig::default(),
        },
        minutes: a.minutes,
        frames: a.frames,
        scenes: a.scene,
        away: a.away,
    };
    let run = RunArgs {
        threads: None,
        progress: a.progress,
        progress_file: None,
    };
    let (bar, mut sink) = run.sink()?;
    let (built, report) = vrprops::report::demo::run(&opt, &mut sink, &mut |stage, f| {
        bar.set_prefix("eval");
        bar.set_message(stage.to_string());
        bar.set_position((f * 1000.0) as u64);
    })?;
    bar.finish_and_clear();
    eprintln!(
        "demo: prop {} ({})",
        built.prop.display(),
        stage_list(&built)
    );
    report.to_lines().iter().for_each(|l| eprintln!("{l}"));
    eprintln!(
        "demo: wrote {} in {:.0} s",
        a.output.join("report.html").display(),
        t0.elapsed().as_secs_f64()
    );
    Ok(())
}

fn track_cmd(a: TrackArgs) -> Result<()> {
    let props = a
        .props
        .iter()
        .map(|p| {
            vrprops::prop::load(p)
                .map(std::sync::Arc::new)
                .with_context(|| format!("loading {}", p.display()))
        })
        .collect::<Result<Vec<_>>>()?;
    let mut spec = a.source.spec()?;
    match &mut spec {
        SourceSpec::Synthetic(o) => {
            (o.frames, o.realtime, o.fps) = (a.frames, a.realtime, a.fps as f32);
        }
        SourceSpec::RealSense { fps, .. } => *fps = a.fps,
        _ => {}
    }
    let session = vrprops::track::session::SessionOptions {
        frames: a.frames,
        background: a.background,
    };
    let summaries = match props.as_slice() {
        [prop] => vec![track_one(&a, prop, &spec, &session)?],
        _ => track_shared(&a, &props, &spec, &session)?,
    };
    for s in &summaries {
        if let Some(e) = &s.error {
            eprintln!("tracker: {e}");
        }
        eprintln!("{}", serde_json::to_string(s)?);
    }
    if let Some(p) = &a.summary {
        let json = match summaries.as_slice() {
            [one] => serde_json::to_vec_pretty(one)?,
            all => serde_json::to_vec_pretty(all)?,
        };
        vrprops::fsio::write_atomic(p, &json)
            .with_context(|| format!("writing {}", p.display()))?;
    }
    Ok(())
}

/// The tracker settings of `vrprops track` for `prop`.
fn track_options(
    a: &TrackArgs,
    prop: &vrprops::prop::Prop,
    spec: &SourceSpec,
) -> vrprops::track::TrackerOptions {
    use vrprops::track::refine::RefineOptions;
    let settings = prop.manifest.track;
    vrprops::track::TrackerOptions {
        every: a.every,
        threads: a.threads,
        provider: a.provider,
        lossless: !spec.is_live(),
        depth_fit: match a.depth_fit {
            None => RefineOptions::from_settings(&settings),
            Some(OnOff::On) => Some(RefineOptions::default().with_settings(&settings)),
            Some(OnOff::Off) => None,
        },
        white_balance: a.white_balance == OnOff::On,
        ..Default::default()
    }
}

/// One prop on its own source.
fn track_one(
    a: &TrackArgs,
    prop: &std::sync::Arc<vrprops::prop::Prop>,
    spec: &SourceSpec,
    session: &vrprops::track::session::SessionOptions,
) -> Result<vrprops::track::session::Summary> {
    let source = spec.open(&prop.mesh, &prop.dataset_config())?;
    let desc = source.describe();
    let opt = track_options(a, prop, spec);
    let names = prop.manifest.blendshapes.clone();
    let mut tracker = vrprops::track::Tracker::new(std::sync::Arc::clone(prop), source, opt)?;
    if let Some(note) = tracker.provider_note() {
        eprintln!("{}: {note}", prop.manifest.name);
    }
    Ok(vrprops::track::session::run(
        &mut tracker,
        desc,
        &names,
        session,
        &mut |line| {
            if !a.quiet {
                println!("{}", serde_json::to_string(line).unwrap_or_default());
            }
        },
    )?)
}

/// Several props from one shared camera; each line gets its prop's name.
fn track_shared(
    a: &TrackArgs,
    props: &[std::sync::Arc<vrprops::prop::Prop>],
    spec: &SourceSpec,
    session: &vrprops::track::session::SessionOptions,
) -> Result<Vec<vrprops::track::session::Summary>> {
    let camera = vrprops::track::Camera::open(spec, std::time::Duration::from_secs(2))?;
    let mut trackers = props
        .iter()
        .map(|p| {
            vrprops::track::Tracker::on_camera(
                std::sync::Arc::clone(p),
                &camera,
                track_options(a, p, spec),
            )
        })
        .collect::<Result<Vec<_>, _>>()?;
    for (t, p) in trackers.iter().zip(props) {
        if let Some(note) = t.provider_note() {
            eprintln!("{}: {note}", p.manifest.name);
        }
    }
    let sources: Vec<String> = props
        .iter()
        .map(|p| format!("{} ({})", camera.describe(), p.manifest.name))
        .collect();
    let names: Vec<Vec<String>> = props
        .iter()
        .map(|p| p.manifest.blendshapes.clone())
        .collect();
    Ok(vrprops::track::session::run_shared(
        &mut trackers,
        &sources,
        &names,
        session,
        &mut |k, line| {
            if a.quiet {
                return;
            }
            if let Ok(serde_json::Value::Object(mut m)) = serde_json::to_value(line) {
                m.insert("prop".into(), props[k].manifest.name.clone().into());
                println!("{}", serde_json::Value::Object(m));
            }
        },
    )?)
}

fn main() {
    use clap::{CommandFactory, FromArgMatches};
    let matches = Cli::command().get_matches();
    let mut cli = Cli::from_arg_matches(&matches).unwrap_or_else(|e| e.exit());
    // Scenario mode chooses its own resolution unless one is given on the command line.
    if let (Command::Simulate(a), Some(m)) =
        (&mut cli.command, matches.subcommand_matches("simulate"))
    {
        a.resolution_given =
            m.value_source("resolution") == Some(clap::parser::ValueSource::CommandLine);
    }
    if let Err(e) = run(cli) {
        eprintln!("error: {e:#}");
        std::process::exit(1);
    }
}
