//! Checks of a job file's names and numbers that its types cannot express. Each
//! refusal names the line of the key (or the `--set` flag that wrote it) and
//! what to write instead, before anything is planned, simulated or written.

use crate::job_file::{ColliderKind, CollisionSpec, JobError, JobFile, SceneSpec};

/// The table the simulator spawns on and renders: Ravens' heightmap workspace,
/// `[x, y]` ranges in metres.
pub const TABLE_XY: [[f64; 2]; 2] = [[0.25, 0.75], [-0.5, 0.5]];

/// Longest `task.name`; it names a folder.
const MAX_NAME_LEN: usize = 64;

/// Every check, in file order.
pub(crate) fn job(job: &JobFile) -> Result<(), JobError> {
    task_name(job)?;
    dataset(job)?;
    if let Some(scene) = &job.spec.scene {
        scene_numbers(job, scene)?;
    }
    if let Some(keep) = job.spec.schedule.as_ref().and_then(|s| s.keep_last) {
        require(
            job,
            keep > 0,
            "schedule.keep_last",
            "schedule.keep_last = 0 would delete every version, the newest too: keep 1 or more, or leave it out to keep all".into(),
        )?;
    }
    if job.spec.train.is_some() {
        require(
            job,
            job.spec.dataset.mode != crate::job_file::DatasetMode::DryRun,
            "dataset.mode",
            "dataset.mode = \"dry-run\" makes no demos, so [train] has nothing to train on: drop one of them".into(),
        )?;
    }
    if let Some(train) = &job.spec.train {
        // The trainer's own rules, so a bad setting is refused before any demo runs.
        train.configs().map_err(|e| {
            job.error_at_key("train", format!("{e}; see docs/job-format.md, [train]"))
        })?;
        require(
            job,
            train.episodes > 0,
            "train.episodes",
            "train.episodes is 0: give the evaluation episodes per operation (1 or more)".into(),
        )?;
        require(
            job,
            job.spec.scene.is_some(),
            "train",
            "[train] needs a [scene]: the policy is evaluated in the simulator".into(),
        )?;
    }
    Ok(())
}

/// `task.name` becomes the default dataset folder `datasets/<name>/`: one plain
/// path component, never `..`, `/` or empty.
fn task_name(job: &JobFile) -> Result<(), JobError> {
    let name = &job.spec.task.name;
    let n = name.get_ref();
    let ok = !n.is_empty()
        && n.len() <= MAX_NAME_LEN
        && n.starts_with(|c: char| c.is_ascii_alphanumeric())
        && n.chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '_' | '-' | '.'));
    if ok {
        return Ok(());
    }
    Err(job.error_at(
        name.span().start,
        format!(
            "task name `{n}` is not usable as a folder name: use 1 to {MAX_NAME_LEN} ASCII letters, digits, `_`, `-` or `.`, starting with a letter or digit"
        ),
    ))
}

fn dataset(job: &JobFile) -> Result<(), JobError> {
    let d = &job.spec.dataset;
    if d.demos_per_transition == 0 {
        return Err(job.error_at_key(
            "dataset.demos_per_transition",
            "demos_per_transition must be at least 1; a build with none would be empty",
        ));
    }
    if d.transitions_per_shard == 0 {
        return Err(job.error_at_key(
            "dataset.transitions_per_shard",
            "transitions_per_shard must be at least 1 (each shard holds that many transitions of one seed)",
        ));
    }
    // Seeds are stored as Parquet int64: the last one must fit.
    let last = u128::from(d.seed) + u128::from(d.demos_per_transition) - 1;
    if last > i64::MAX as u128 {
        return Err(job.error_at_key(
            "dataset.seed",
            format!(
                "seeds run from {} to {last}, past the largest stored seed {}; lower dataset.seed",
                d.seed,
                i64::MAX
            ),
        ));
    }
    let f = d.max_failed_fraction;
    if !(0.0..=1.0).contains(&f) {
        return Err(job.error_at_key(
            "dataset.max_failed_fraction",
            format!("max_failed_fraction is {f}; it must be a fraction between 0 and 1"),
        ));
    }
    trajectory(job)
}

/// The trajectory settings, checked whatever `record` says, so a typo is
/// caught before someone switches it on.
fn trajectory(job: &JobFile) -> Result<(), JobError> {
    use crate::job_file::{Frames, PHYSICS_HZ};
    let d = &job.spec.dataset;
    let fps = d.fps;
    if !(1..=50).contains(&fps) || !PHYSICS_HZ.is_multiple_of(fps) {
        let rates: Vec<String> = (1..=50)
            .filter(|r| PHYSICS_HZ.is_multiple_of(*r))
            .map(|r| r.to_string())
            .collect();
        return Err(job.error_at_key(
            "dataset.fps",
            format!(
                "fps is {fps}; it must divide the physics rate ({PHYSICS_HZ} Hz) so every frame falls on a step: one of {}",
                rates.join(", ")
            ),
        ));
    }
    let [w, h] = d.resolution;
    if !(16..=640).contains(&w) || !(16..=480).contains(&h) {
        return Err(job.error_at_key(
            "dataset.resolution",
            format!(
                "resolution is [{w}, {h}]; width must be 16-640 and height 16-480 pixels (the Ravens cameras' own size is [640, 480]; policies usually take [256, 192] or [224, 224])"
            ),
        ));
    }
    if d.trajectory() && d.frames == Frames::Video && (w % 2 == 1 || h % 2 == 1) {
        return Err(job.error_at_key(
            "dataset.resolution",
            format!(
                "resolution is [{w}, {h}]; H.264 video (frames = \"video\") needs an even width and height: use [{}, {}], or frames = \"images\"",
                w + w % 2,
                h + h % 2
            ),
        ));
    }
    if d.trajectory() && d.mode == crate::job_file::DatasetMode::DryRun {
        return Err(job.error_at_key(
            "dataset.record",
            "record = \"trajectory\" records simulated frames, and mode = \"dry-run\" simulates nothing: drop one of them",
        ));
    }
    Ok(())
}

/// Refuses `value` unless `ok`, at `key`.
fn require(job: &JobFile, ok: bool, key: &str, message: String) -> Result<(), JobError> {
    if ok {
        Ok(())
    } else {
        Err(job.error_at_key(key, message))
    }
}

/// A footprint radius `r` of fixed object `i` that fits a spawn area `width` across.
pub fn footprint_fits(
    job: &JobFile,
    i: usize,
    name: &str,
    r: f64,
    width: f64,
) -> Result<(), JobError> {
    require(
        job,
        r.is_finite() && r > 0.0,
        &format!("scene.fixed.{i}.footprint_m"),
        format!("footprint_m of `{name}` is {r}; give a radius in metres above 0"),
    )?;
    require(
        job,
        2.0 * r <= width + 1e-12,
        &format!("scene.fixed.{i}.footprint_m"),
        format!(
            "`{name}` has a footprint {r:.3} m across its centre, but [scene.spawn] is only {width:.3} m wide: it would stand off the spawn area; shrink the footprint or widen [scene.spawn]"
        ),
    )
}

fn collision_numbers(job: &JobFile, key: &str, c: &CollisionSpec) -> Result<(), JobError> {
    if let Some(r) = c.resolution {
        require(
            job,
            (8..=512).contains(&r),
            &format!("{key}.resolution"),
            format!("resolution is {r}; give 8 to 512 voxels (64 is VHACD's default)"),
        )?;
    }
    if let Some(v) = c.concavity {
        require(
            job,
            v.is_finite() && v > 0.0 && v <= 1.0,
            &format!("{key}.concavity"),
            format!(
                "concavity is {v}; give a fraction of the mesh's size above 0 and at most 1 (0.01 is VHACD's default)"
            ),
        )?;
    }
    if let Some(n) = c.max_hulls {
        require(
            job,
            (1..=1024).contains(&n),
            &format!("{key}.max_hulls"),
            format!("max_hulls is {n}; give 1 to 1024"),
        )?;
    }
    if let Some(n) = c.max_hull_vertices {
        require(
            job,
            (8..=100_000).contains(&n),
            &format!("{key}.max_hull_vertices"),
            format!("max_hull_vertices is {n}; give 8 to 100000 (64 is the default)"),
        )?;
    }
    Ok(())
}

fn scene_numbers(job: &JobFile, scene: &SceneSpec) -> Result<(), JobError> {
    let t = scene.tolerance;
    require(
        job,
        t.position_m.is_finite() && t.position_m > 0.0 && t.position_m <= 1.0,
        "scene.tolerance.position_m",
        format!(
            "tolerance.position_m is {}; give a distance in metres above 0 and at most 1 (the paper uses 0.01 or 0.06)",
            t.position_m
        ),
    )?;
    require(
        job,
        t.yaw_deg.is_finite() && t.yaw_deg > 0.0 && t.yaw_deg <= 180.0,
        "scene.tolerance.yaw_deg",
        format!(
            "tolerance.yaw_deg is {}; give an angle in degrees above 0 and at most 180 (the paper uses 15)",
            t.yaw_deg
        ),
    )?;
    for (axis, range, table) in [
        ("x", scene.spawn.x, TABLE_XY[0]),
        ("y", scene.spawn.y, TABLE_XY[1]),
    ] {
        let [lo, hi] = range;
        require(
            job,
            lo.is_finite() && hi.is_finite() && lo < hi && lo >= table[0] && hi <= table[1],
            &format!("scene.spawn.{axis}"),
            format!(
                "spawn.{axis} is [{lo}, {hi}]; give [min, max] with min < max inside the table, {axis} {} to {} m",
                table[0], table[1]
            ),
        )?;
    }
    let width = (scene.spawn.x[1] - scene.spawn.x[0]).min(scene.spawn.y[1] - scene.spawn.y[0]);
    for (i, f) in scene.fixed.iter().enumerate() {
        // Without one, the scene model derives it from the geometry and checks it there.
        if let Some(r) = f.footprint_m {
            footprint_fits(job, i, &f.name, r, width)?;
        }
        if let Some(c) = &f.collision {
            collision_numbers(job, &format!("scene.fixed.{i}.collision"), c)?;
        }
        if let Some([lo, hi]) = f.yaw {
            require(
                job,
                lo.is_finite() && hi.is_finite() && lo <= hi,
                &format!("scene.fixed.{i}.yaw"),
                format!(
                    "yaw of `{}` is [{lo}, {hi}]; give [min, max] in radians with min <= max",
                    f.name
                ),
            )?;
        }
    }
    for (name, e) in &scene.entities {
        if let Some(c) = &e.collision {
            let key = format!("scene.entities.{name}.collision");
            collision_numbers(job, &key, c)?;
            require(
                job,
                c.shape != ColliderKind::Trimesh,
                &key,
                format!(
                    "entity `{name}` cannot collide as a triangle mesh (a moving triangle mesh passes through others); use \"hull\", \"hulls\" or \"decomposition\""
                ),
            )?;
        }
    }
    if let Some(n) = scene.drawn_triangles {
        require(
            job,
            (12..=1_000_000).contains(&n),
            "scene.drawn_triangles",
            format!(
                "drawn_triangles is {n}; give 12 to 1000000 (the most triangles an object is drawn with)"
            ),
        )?;
    }
    if let Some(n) = scene.max_mesh_triangles {
        require(
            job,
            (1..=20_000_000).contains(&n),
            "scene.max_mesh_triangles",
            format!("max_mesh_triangles is {n}; give 1 to 20000000"),
        )?;
    }
    for (name, slot) in &scene.positions {
        if let Some(yaws) = &slot.yaw_deg {
            require(
                job,
                yaws.len() == slot.slots.len() && yaws.iter().all(|y| y.is_finite()),
                &format!("scene.positions.{name}.yaw_deg"),
                format!(
                    "position `{name}` has {} slots and {} yaw_deg values; give one finite angle in degrees per slot",
                    slot.slots.len(),
                    yaws.len()
                ),
            )?;
        }
        for (k, point) in slot.slots.iter().enumerate() {
            require(
                job,
                point.iter().all(|v| v.is_finite() && v.abs() <= 1.0),
                &format!("scene.positions.{name}.slots.{k}"),
                format!(
                    "slot {k} of position `{name}` is {point:?}; give [x, y, z] in metres, each within 1 m of its object's frame"
                ),
            )?;
        }
    }
    Ok(())
}
