//! Scene files: bundled scenes check, broken scenes give the documented errors, every shape
//! samples sensibly, and random mutations of a scene never panic the parser or the builder.

use loam::SceneSource;
use loam_base::Real;
use proptest::prelude::*;
use scene::Overrides;
use std::path::PathBuf;

fn test_scene(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("scenes").join(name)
}

fn error_of(name: &str) -> String {
    let source = SceneSource::resolve(Some(test_scene(name).to_str().unwrap())).unwrap();
    match loam::check_scene(&source, Overrides::default()) {
        Ok(_) => panic!("{name} was accepted"),
        Err(e) => format!("{e:#}"),
    }
}

#[test]
fn bundled_scenes_check() {
    for (name, _) in loam::BUNDLED {
        let source = SceneSource::resolve(Some(name)).unwrap();
        let r = loam::check_scene(&source, Overrides::default()).unwrap();
        assert!(r.bodies.iter().all(|b| b.particles > 0), "{name}");
        // Each scene runs exactly the terms it names; the first step is bounded by its
        // fastest physics (sound in water, contact duration for grains).
        // Every coupled scene's terms, with its water solver.
        let coupled = |water: &'static str| {
            vec![
                water,
                "sph.akinci_boundary",
                "dem.contact",
                "capillary.bridge",
                "seepage.drag",
                "seepage.buoyancy",
                "adhesion.akinci",
            ]
        };
        let (terms, bound) = match *name {
            "soil-pouring-sand" => (vec!["dem.contact"], "dem.contact_time"),
            n if n.starts_with("soil-pouring") => (vec!["dem.contact", "capillary.bridge"], "dem.contact_time"),
            // Examples 2–5: incompressible water at rest (or still to come from an emitter),
            // grains in sub-steps: `max_dt` first.
            n if n.ends_with("no-adhesion") => {
                let mut terms = coupled("sph.dfsph");
                terms.retain(|t| *t != "adhesion.akinci");
                (terms, "max_dt")
            }
            n if (n.starts_with("dam-") && !n.starts_with("dam-break"))
                || n.starts_with("chess-")
                || n.starts_with("bunny-")
                || n.starts_with("valley-") =>
            {
                (coupled("sph.dfsph"), "max_dt")
            }
            // Water at rest: the incompressible solver's first step is its largest.
            "dam-break" => (vec!["sph.dfsph", "sph.akinci_boundary"], "max_dt"),
            _ => (vec!["sph.wcsph", "sph.akinci_boundary"], "sph.cfl"),
        };
        assert_eq!(r.terms, terms, "{name}");
        assert!(
            r.initial_dt > 0.0 && r.initial_bound == bound,
            "{name}: {} {}",
            r.initial_dt,
            r.initial_bound
        );
        assert!(r.memory_bytes > 0.0);
    }
    // The bundled files are the ones in scenes/.
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../scenes");
    let mut on_disk: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .flatten()
        .filter_map(|e| {
            e.file_name()
                .to_str()
                .and_then(|n| n.strip_suffix(".toml"))
                .map(str::to_owned)
        })
        .collect();
    on_disk.sort();
    let mut bundled: Vec<String> = loam::BUNDLED.iter().map(|(n, _)| (*n).to_owned()).collect();
    bundled.sort();
    assert_eq!(on_disk, bundled);
}

#[test]
fn broken_scenes_name_the_key_and_what_to_change() {
    let cases: &[(&str, &[&str])] = &[
        (
            "bad-misspelt-key.toml",
            &["bodies[0].velocty", "line 13", "unknown field `velocty`", "`velocity`"],
        ),
        (
            "bad-wrong-type.toml",
            &["bodies[0].shape.sphere.radius", "line 12", "expected f64"],
        ),
        (
            "bad-missing-field.toml",
            &["bodies[0]", "line 9", "missing field `material`"],
        ),
        (
            "bad-negative-radius.toml",
            &[
                "bodies[0] (\"w\").shape.sphere",
                "`radius` must be a positive length in m, got -0.1",
            ],
        ),
        (
            "bad-zero-radius.toml",
            &["simulation.particle_radius", "must be a positive length in m, got 0"],
        ),
        (
            "bad-outside-domain.toml",
            &[
                "bodies[0] (\"w\")",
                "outside the domain",
                "enlarge [simulation.domain] or move the body",
            ],
        ),
        ("bad-empty-mesh.toml", &["shape.mesh", "empty.obj", "no triangles"]),
        (
            "bad-open-mesh.toml",
            &["shape.mesh", "not closed", "3 edges", "close the holes"],
        ),
        (
            "bad-emitter-in-wall.toml",
            &["emitters[0] (\"pipe\")", "overlaps a wall", "move `center`"],
        ),
        (
            "bad-too-thin.toml",
            &["bodies[0] (\"w\")", "no particles", "thinner than the particle spacing"],
        ),
        (
            "bad-duplicate-term.toml",
            &[
                "terms[1].kind",
                "`sph.wcsph` is listed twice",
                "also terms[0]",
                "line 13",
            ],
        ),
        (
            "bad-two-water-solvers.toml",
            &[
                "terms[1].kind",
                "two solvers, `sph.wcsph` (terms[0]) and `sph.dfsph`",
                "a scene uses one",
                "line 13",
            ],
        ),
        (
            "bad-emitter-outside-domain.toml",
            &[
                "emitters[0] (\"pipe\")",
                "outside the domain",
                "enlarge [simulation.domain]",
            ],
        ),
        (
            "bad-zero-fps.toml",
            &[
                "simulation.fps",
                "positive number of frames per simulated second, got 0",
            ],
        ),
        (
            "bad-duplicate-body-name.toml",
            &["bodies[1].name", "`w` is also bodies[0]'s", "unique", "line 18"],
        ),
        (
            "bad-by-body-unknown.toml",
            &[
                "terms[1].by_body.dam-rigth",
                "not a soil body",
                "soil bodies: dam-right",
                "line 16",
            ],
        ),
        (
            "bad-too-big.toml",
            &["particle_radius", "GiB are available", "raise `particle_radius`"],
        ),
    ];
    for (file, needles) in cases {
        let e = error_of(file);
        for n in *needles {
            assert!(e.contains(n), "{file}: `{n}` missing from: {e}");
        }
        assert!(e.contains(file), "{file}: the message names the file: {e}");
    }
}

#[test]
fn every_shape_kind_samples_about_its_volume() {
    let source = SceneSource::resolve(Some(test_scene("ok-funnel.toml").to_str().unwrap())).unwrap();
    let (_, built) = source.build(Overrides::default()).unwrap();
    let spacing = 2.0 * built.particle_radius;
    let count = |name: &str| built.bodies.iter().find(|b| b.name == name).unwrap().particles as f64;
    // Water bodies: each particle stands for a spacing³ of water; with particle centres at
    // least half a spacing inside, the lattice loses up to one layer per side, so the count
    // × spacing³ is the volume to within 3 spacings / size (25 % here).
    let cube = 0.3f64.powi(3);
    assert!(
        (count("cube") * spacing.powi(3) / cube - 1.0).abs() < 0.25,
        "{}",
        count("cube")
    );
    let block = 0.6f64.powi(3) - 4.0 / 3.0 * std::f64::consts::PI * 0.2f64.powi(3);
    assert!(
        (count("holed-block") * spacing.powi(3) / block - 1.0).abs() < 0.25,
        "{}",
        count("holed-block")
    );
    // Boundaries: particle count × spacing² against the surface area.
    let floor = 1.0 * 1.0;
    assert!((count("floor") * spacing * spacing / floor - 1.0).abs() < 0.15);
    let cup_area = std::f64::consts::PI * 0.3f64.powi(2) + 2.0 * std::f64::consts::PI * 0.3 * 0.4;
    let r_out = 0.3 + 0.6 * spacing; // the layer sits 0.6 spacing outside
    let cup_layer = std::f64::consts::PI * r_out * r_out + 2.0 * std::f64::consts::PI * r_out * 0.4;
    let ratio = count("cup") * spacing * spacing / cup_area;
    assert!(ratio > 0.8 && ratio < 1.3 * cup_layer / cup_area, "cup ratio {ratio}");
    for b in &built.bodies {
        assert!(b.particles > 0, "{}", b.name);
    }
    assert_eq!(built.emitters.len(), 1);
}

#[test]
fn emitters_add_water_at_their_rate() {
    let source = SceneSource::resolve(Some(test_scene("ok-funnel.toml").to_str().unwrap())).unwrap();
    let (_, built) = source.build(Overrides::default()).unwrap();
    let spacing = 2.0 * built.particle_radius;
    let rate = built.emitters[0].rate(spacing);
    let before = built.state.water.len();
    let mut runner = scene::SceneRunner::new(built).unwrap();
    runner.advance_to(0.1).unwrap();
    let added = (runner.state.water.len() - before) as f64;
    // Layers leave every spacing/speed = 0.04 s: at t = 0, 0.04, 0.08.
    assert!((added - rate * 0.12).abs() < 1e-9, "added {added}, rate {rate}");
    let mut ids = runner.state.water.id.clone();
    ids.sort_unstable();
    ids.dedup();
    assert_eq!(ids.len(), runner.state.water.len(), "ids stay unique");
}

/// Random edits of the default scene's text.
fn mutate(text: &str, kind: u8, at: usize, len: usize, junk: &str) -> String {
    let at = at % (text.len() + 1);
    let at = (0..=at).rev().find(|i| text.is_char_boundary(*i)).unwrap_or(0);
    let end = (at + len).min(text.len());
    let end = (end..=text.len())
        .find(|i| text.is_char_boundary(*i))
        .unwrap_or(text.len());
    match kind % 4 {
        0 => format!("{}{}", &text[..at], &text[end..]),
        1 => format!("{}{junk}{}", &text[..at], &text[at..]),
        2 => format!("{}{junk}{}", &text[..at], &text[end..]),
        _ => {
            let lines: Vec<&str> = text.lines().collect();
            let k = at % lines.len().max(1);
            let mut l = lines.clone();
            l.insert(k, lines.get(k).copied().unwrap_or(""));
            l.join("\n")
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 200, ..ProptestConfig::default() })]
    #[test]
    fn mutated_scenes_never_panic(kind in 0u8..4, at in 0usize..4000, len in 0usize..40, junk in "[-0-9a-z_.=\\[\\]{}\" ,\n]{0,12}") {
        let text = mutate(loam::BUNDLED[0].1, kind, at, len, &junk);
        let path = PathBuf::from("scenes/mutated.toml");
        if let Ok(file) = scene::parse(&text, &path) {
            // Keep the particle count small whatever the mutation did to the radius.
            let _ = scene::build(&file, &path, Overrides { particle_radius: Some(0.05), scale: None });
        }
    }
}

/// Every bundled scene, coarse (an eighth of its particles; the valley, whose walls are thin,
/// a third), runs to its end time (at most 1 s: past every first impact) without a watchdog
/// stop, without a watchdog warning and without a particle leaving its container (the scenes with open cups would remove and
/// count it: none may).
#[test]
fn bundled_scenes_pass_their_own_watchdog() {
    bundled_scenes_against_their_watchdog(|name| if name == "valley-three-dams" { 0.34 } else { 0.125 }, 1.0);
}

/// The same at the bundled size, each scene to its end time (~30 min on 2 cores; README, "Against
/// their own watchdog"): `cargo test --release -p integration-tests --test root -- --ignored
/// at_their_size`.
#[test]
#[ignore = "the bundled scenes at their size: ~30 min"]
fn bundled_scenes_pass_their_own_watchdog_at_their_size() {
    bundled_scenes_against_their_watchdog(|_| 1.0, Real::INFINITY);
}

/// Runs every bundled scene at `scale(name)` of its particles to its end time or `until` (s),
/// whichever is first; fails naming each scene that stopped, warned or lost a particle.
fn bundled_scenes_against_their_watchdog(scale: impl Fn(&str) -> Real, until: Real) {
    let mut failed = Vec::new();
    for (name, _) in loam::BUNDLED {
        let source = SceneSource::resolve(Some(name)).unwrap();
        let (_, built) = source
            .build(Overrides {
                particle_radius: None,
                scale: Some(scale(name)).filter(|&s| s != 1.0),
            })
            .unwrap();
        let end = built.end_time.min(until);
        let mut runner = scene::run::SceneRunner::new(built).unwrap();
        if let Err(e) = runner.advance_to(end) {
            failed.push(format!("{name}: {e}"));
            continue;
        }
        let stats = runner.solver.stats();
        if !stats.warnings.is_empty() {
            failed.push(format!("{name}: {:?}", stats.warnings));
        }
        let moving = (runner.state.water.len() + runner.state.soil.len()) as u64 + stats.escaped_removed;
        eprintln!("{name}: {} of {moving} escaped", stats.escaped_removed);
        if stats.escaped_removed > 0 {
            failed.push(format!(
                "{name}: {} of {moving} particles escaped",
                stats.escaped_removed
            ));
        }
    }
    assert!(failed.is_empty(), "{failed:#?}");
}
