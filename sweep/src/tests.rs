#![allow(clippy::unwrap_used, clippy::expect_used)]
use crate::manifest::*;
use crate::slurm::*;
use crate::state::*;
use std::path::{Path, PathBuf};

fn planned(id: &str, n: usize, hash: &str) -> PlannedExperiment {
    PlannedExperiment {
        id: id.into(),
        name: Some(id.into()),
        source: PathBuf::from(format!("/x/{id}.lua")),
        config_json: format!("{{\"name\": \"{id}\"}}"),
        config_hash: hash.into(),
        paths_file: PathBuf::from("paths.json"),
        paths_hash: "00000000000000aa".into(),
        path_count: n,
    }
}

fn plan(sweep: &Path) -> Manifest {
    let exps = [
        planned("a", 10, "0000000000000001"),
        planned("b", 3, "0000000000000002"),
    ];
    let m = Manifest::plan(&exps, 4, PathBuf::from("/work"), "9.9.9").unwrap();
    m.save(sweep, &exps).unwrap();
    m
}

#[test]
fn plan_cuts_each_experiment_into_contiguous_ranges_numbered_across_experiments() {
    let dir = tempfile::tempdir().unwrap();
    let m = plan(dir.path());
    let got: Vec<(usize, &str, [usize; 2])> = m
        .tasks
        .iter()
        .map(|t| (t.index, t.experiment.as_str(), t.paths))
        .collect();
    assert_eq!(
        got,
        vec![
            (0, "a", [0, 4]),
            (1, "a", [4, 8]),
            (2, "a", [8, 10]),
            (3, "b", [0, 3]),
        ]
    );
    assert_eq!(m.tasks[2].output, PathBuf::from("tasks/a/8-10"));
    let back = Manifest::load(dir.path(), "9.9.9").unwrap();
    assert_eq!(back, m);
    assert!(m.differences(&back).is_empty());
    assert_eq!(
        std::fs::read_to_string(dir.path().join("experiments/b.json")).unwrap(),
        "{\"name\": \"b\"}\n"
    );
    // Another version, a bad index, zero paths per task, an empty experiment.
    let e = Manifest::load(dir.path(), "1.0.0").unwrap_err().to_string();
    assert!(
        e.contains("planned by loci 9.9.9") && e.contains("this is loci 1.0.0"),
        "{e}"
    );
    let e = m.task(dir.path(), 4).unwrap_err().to_string();
    assert!(
        e.contains("task index 4 is out of range") && e.contains("4 tasks"),
        "{e}"
    );
    assert!(Manifest::plan(&[planned("a", 3, "1")], 0, "/".into(), "1").is_err());
    let e = Manifest::plan(&[planned("a", 0, "1")], 2, "/".into(), "1").unwrap_err();
    assert!(e.to_string().contains("has no path"), "{e}");
    // A changed experiment is a difference.
    let other = Manifest::plan(
        &[
            planned("a", 10, "0000000000000009"),
            planned("b", 3, "0000000000000002"),
        ],
        4,
        PathBuf::from("/work"),
        "9.9.9",
    )
    .unwrap();
    let d = m.differences(&other);
    assert_eq!(d.len(), 1, "{d:?}");
    assert!(d[0].contains("experiment `a` changed"), "{d:?}");
}

#[test]
fn a_manifest_with_a_task_outside_its_experiment_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let mut m = plan(dir.path());
    m.tasks[2].paths = [8, 11];
    let p = dir.path().join(MANIFEST_FILE);
    std::fs::write(&p, serde_json::to_string(&m).unwrap()).unwrap();
    let e = Manifest::load(dir.path(), "9.9.9").unwrap_err().to_string();
    assert!(e.contains("task 2 does not fit experiment `a`"), "{e}");
    std::fs::write(&p, "{\"format\": \"something-else\"}").unwrap();
    let e = Manifest::load(dir.path(), "9.9.9").unwrap_err().to_string();
    assert!(e.contains("not a sweep manifest"), "{e}");
}

#[test]
fn experiment_ids_are_stems_disambiguated_by_their_folder() {
    let ids = experiment_ids(&[
        "scripts/helsinki/loci.lua".into(),
        "scripts/monaco/loci.lua".into(),
        "scripts/helsinki/coarse.lua".into(),
        "x/odo metry.json".into(),
    ])
    .unwrap();
    assert_eq!(ids, ["helsinki-loci", "monaco-loci", "coarse", "odo_metry"]);
    let e = experiment_ids(&["a/x.lua".into(), "a/x.json".into()]).unwrap_err();
    assert!(
        e.to_string().contains("would both be experiment `a-x`"),
        "{e}"
    );
}

#[test]
fn array_specs_compress_runs_and_states_parse_arrays_and_skip_steps() {
    assert_eq!(array_spec(&[0, 1, 2, 3, 7, 9, 10, 11, 12]), "0-3,7,9-12");
    assert_eq!(array_spec(&[5]), "5");
    let mut m = Default::default();
    parse_states(
        "12_0|COMPLETED\n12_1|FAILED\n12_1.batch|FAILED\n12_[3-5%2]|PENDING\n12_2|RUNNING\n13|RUNNING\nbad\n",
        &mut m,
    );
    let get = |i: usize| m.get(&("12".to_owned(), i)).map(String::as_str);
    assert_eq!(get(0), Some("COMPLETED"));
    assert_eq!(get(1), Some("FAILED"));
    assert_eq!(get(2), Some("RUNNING"));
    assert_eq!(get(4), Some("PENDING"));
    assert_eq!(get(5), Some("PENDING"));
    assert_eq!(m.len(), 6);
    assert!(is_active("RUNNING") && is_active("PENDING") && !is_active("CANCELLED by 0"));
}

#[test]
fn the_sbatch_script_carries_the_options_and_refuses_what_a_shell_line_cannot() {
    let o = SbatchOptions {
        partition: Some("short".into()),
        time: Some("01:30:00".into()),
        cpus_per_task: 4,
        mem: Some("8G".into()),
        max_parallel: Some(3),
        job_name: "loci-sweep".into(),
    };
    let s = render_sbatch(
        Path::new("/sw/s1"),
        Path::new("/work"),
        Path::new("/bin/lo ci"),
        &[0, 1, 2, 5],
        &o,
    )
    .unwrap();
    for line in [
        "#SBATCH --array=0-2,5%3",
        "#SBATCH --output=/sw/s1/logs/task-%a-job-%A.log",
        "#SBATCH --chdir=/work",
        "#SBATCH --cpus-per-task=4",
        "#SBATCH --partition=short",
        "#SBATCH --time=01:30:00",
        "#SBATCH --mem=8G",
        "exec '/bin/lo ci' sweep task '/sw/s1' --index \"$SLURM_ARRAY_TASK_ID\"",
    ] {
        assert!(s.lines().any(|l| l == line), "{line} not in\n{s}");
    }
    let bad = |f: &dyn Fn(&mut SbatchOptions)| {
        let mut x = o.clone();
        f(&mut x);
        render_sbatch(Path::new("/s"), Path::new("/w"), Path::new("/l"), &[0], &x).is_err()
    };
    assert!(bad(&|x| x.partition = Some("a\n#SBATCH --x".into())));
    assert!(bad(&|x| x.time = Some("1:2:3:4".into())));
    assert!(bad(&|x| x.mem = Some("8G; rm".into())));
    assert!(bad(&|x| x.max_parallel = Some(0)));
    assert!(bad(&|x| x.cpus_per_task = 0));
    assert!(check_time("2-12:00:00").is_ok() && check_time("90").is_ok());
    assert!(
        render_sbatch(
            Path::new("/a b"),
            Path::new("/w"),
            Path::new("/l"),
            &[0],
            &o
        )
        .is_err()
    );
}

#[test]
fn a_claim_becomes_done_only_with_its_marker_and_a_dead_owner_reads_as_failed() {
    let dir = tempfile::tempdir().unwrap();
    let m = plan(dir.path());
    let t = &m.tasks[1];
    let never = |_: &Owner| -> Option<bool> { None };
    assert_eq!(
        task_states(dir.path(), &m.tasks, &never)[1].state,
        TaskState::Pending
    );
    let c = Claim::start(dir.path(), t).unwrap();
    std::fs::write(c.dir.join("paths.csv"), "a\n1\n").unwrap();
    assert_eq!(
        task_states(dir.path(), &m.tasks, &never)[1].state,
        TaskState::Running
    );
    let done = c.finish(&["paths.csv"], 1.5).unwrap();
    assert_eq!(done, dir.path().join("tasks/a/4-8"));
    let marker = read_done(dir.path(), t, true).unwrap().unwrap();
    assert_eq!(marker.files[0].bytes, 4);
    let s = task_states(dir.path(), &m.tasks, &never);
    assert_eq!(s[1].state, TaskState::Done);
    assert!(partial_dirs(dir.path(), t).is_empty());
    // A changed output is caught.
    std::fs::write(done.join("paths.csv"), "a\n2\n").unwrap();
    let e = read_done(dir.path(), t, true).unwrap_err().to_string();
    assert!(e.contains("paths.csv has hash"), "{e}");
    // Same size, other bytes: `status` checks the hashes as `merge` does, so it does not
    // call the task done (issue 28 item 14).
    let s = task_states(dir.path(), &m.tasks, &never);
    assert_eq!(s[1].state, TaskState::Failed);
    assert!(
        s[1].detail.contains("paths.csv has hash"),
        "{}",
        s[1].detail
    );
    std::fs::write(done.join("paths.csv"), "a\n22\n").unwrap();
    assert_eq!(
        task_states(dir.path(), &m.tasks, &never)[1].state,
        TaskState::Failed
    );

    // A partial folder whose process is gone (a pid that cannot exist) is a failure.
    let t0 = &m.tasks[0];
    let c = Claim::start(dir.path(), t0).unwrap();
    let owner = Owner {
        host: host_name(),
        pid: u32::MAX - 1,
        slurm_job: None,
    };
    std::fs::write(
        c.dir.join(OWNER_FILE),
        serde_json::to_string(&owner).unwrap(),
    )
    .unwrap();
    let s = task_states(dir.path(), &m.tasks, &never);
    assert_eq!(s[0].state, TaskState::Failed);
    assert!(s[0].detail.contains("interrupted"), "{}", s[0].detail);
    // A new claim removes it; a failure is recorded and then cleared by a success.
    let c = Claim::start(dir.path(), t0).unwrap();
    assert_eq!(partial_dirs(dir.path(), t0).len(), 1);
    c.fail("boom\nmore", 1).unwrap();
    let s = task_states(dir.path(), &m.tasks, &never);
    assert_eq!(s[0].state, TaskState::Failed);
    assert_eq!(s[0].detail, "exit 1: boom");
    let c = Claim::start(dir.path(), t0).unwrap();
    std::fs::write(c.dir.join("x"), "1").unwrap();
    c.finish(&["x"], 0.1).unwrap();
    assert!(!failure_file(dir.path(), t0).exists());
    assert_eq!(
        task_states(dir.path(), &m.tasks, &never)[0].state,
        TaskState::Done
    );
}

#[test]
fn a_slurm_owner_is_alive_only_while_squeue_lists_its_task() {
    let mut v = SlurmView {
        squeue_ok: true,
        ..Default::default()
    };
    v.states.insert(("7".into(), 2), "RUNNING".into());
    let o = |job: &str| Owner {
        host: "elsewhere".into(),
        pid: 1,
        slurm_job: Some(job.into()),
    };
    assert_eq!(v.owner_alive(&o("7_2")), Some(true));
    assert_eq!(v.owner_alive(&o("7_3")), Some(false));
    v.squeue_ok = false;
    assert_eq!(v.owner_alive(&o("7_2")), None);
}
