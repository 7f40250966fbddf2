//! `loci sweep`: planned, run as separate task processes (locally and on a real single-node
//! Slurm cluster started by `scripts/slurm-local.sh`), killed mid-way, resubmitted, merged —
//! and the merge compared byte for byte with one `loci run` per experiment.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use common::{loci, ok};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

const RESULT_FILES: [&str; 4] = ["paths.csv", "steps.csv", "summary.json", "mass_within.svg"];

struct Fixture {
    dir: tempfile::TempDir,
    a: String,
    b: String,
}

impl Fixture {
    fn p(&self, n: &str) -> String {
        self.dir.path().join(n).display().to_string()
    }
}

/// Two experiments on 8 Helsinki paths: the MSM expert with the tag-similarity matcher, and
/// the coarse matcher behind a Lua fusion rule that busy-waits ~15 ms per step (so a task
/// lasts long enough to be killed mid-way); both run locally once, the reference.
fn fixture() -> Fixture {
    let dir = tempfile::tempdir().unwrap();
    let p = |n: &str| dir.path().join(n).display().to_string();
    let (map, paths) = common::helsinki_map_and_paths(dir.path(), 8, 600.0, 11);
    let script = |name: &str, body: &str| {
        let f = p(&format!("{name}.lua"));
        std::fs::write(
            &f,
            format!(
                r#"return {{ name = "{name}-run", map = "{map}", paths = "{paths}", output = "{}", {body} }}"#,
                p(&format!("local-{name}"))
            ),
        )
        .unwrap();
        f
    };
    let a = script(
        "a",
        r#"experts = { { type = "msm", matcher = { type = "tag-similarity" } } }"#,
    );
    let b = script(
        "b",
        r#"experts = { { type = "msm", matcher = { type = "coarse" } } },
           fusion = { rule = function(step)
             local t = os.clock() + 0.015
             while os.clock() < t do end
             return { msm = 1.0 }
           end }"#,
    );
    ok(&["run", &a]);
    ok(&["run", &b]);
    Fixture { dir, a, b }
}

fn assert_merge_equals_local(f: &Fixture, results: &str) {
    for (id, local) in [("a", "local-a"), ("b", "local-b")] {
        for file in RESULT_FILES {
            let want = std::fs::read(Path::new(&f.p(local)).join(file)).unwrap();
            let got = std::fs::read(Path::new(results).join(id).join(file)).unwrap();
            assert!(
                want == got,
                "{id}/{file} differs from the local run:\n--- local\n{}\n--- merged\n{}",
                String::from_utf8_lossy(&want),
                String::from_utf8_lossy(&got)
            );
        }
    }
    let table = std::fs::read_to_string(Path::new(results).join("table.csv")).unwrap();
    assert_eq!(table.lines().count(), 3, "{table}");
    assert!(
        table.lines().nth(1).unwrap().starts_with("a,a-run,8,1,"),
        "{table}"
    );
    let md = std::fs::read_to_string(Path::new(results).join("table.md")).unwrap();
    assert!(
        md.contains("| b | b-run | 8 |") && md.contains(" ± "),
        "{md}"
    );
}

fn status_json(sweep: &str, env: &[(&str, &str)]) -> serde_json::Value {
    let mut c = Command::new(env!("CARGO_BIN_EXE_loci"));
    c.args(["sweep", "status", sweep, "--json"])
        .current_dir(env!("CARGO_MANIFEST_DIR"));
    for (k, v) in env {
        c.env(k, v);
    }
    let out = c.output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

fn state_of(status: &serde_json::Value, index: usize) -> String {
    status["tasks"][index]["state"].as_str().unwrap().to_owned()
}

fn partial_of(sweep: &str, experiment: &str, range: &str) -> Option<PathBuf> {
    let dir = Path::new(sweep).join("tasks").join(experiment);
    std::fs::read_dir(dir)
        .ok()?
        .filter_map(|e| e.ok())
        .find_map(|e| {
            let name = e.file_name().to_string_lossy().into_owned();
            (name.starts_with(&format!(".{range}.partial-"))
                && e.path().join("OWNER.json").exists())
            .then(|| e.path())
        })
}

fn mtime(p: &Path) -> std::time::SystemTime {
    std::fs::metadata(p).unwrap().modified().unwrap()
}

#[test]
fn a_local_sweep_killed_mid_way_and_resubmitted_merges_to_exactly_the_local_runs() {
    let f = fixture();
    let sweep = f.p("sweep");
    let out = ok(&[
        "sweep",
        "plan",
        &f.a,
        &f.b,
        "-o",
        &sweep,
        "--paths-per-task",
        "2",
    ]);
    let listing = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(
        listing.contains("a\t8\t4\t") && listing.contains("b\t8\t4\t"),
        "{listing}"
    );
    let m: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(Path::new(&sweep).join("manifest.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(m["tasks"].as_array().unwrap().len(), 8);
    assert_eq!(m["tasks"][5]["experiment"], "b");
    assert_eq!(m["tasks"][5]["paths"], serde_json::json!([2, 4]));
    assert_eq!(m["tasks"][5]["output"], "tasks/b/2-4");
    assert_eq!(m["loci_version"], env!("CARGO_PKG_VERSION"));
    assert_eq!(
        m["tasks"][5]["config_hash"],
        m["experiments"][1]["config_hash"]
    );
    // Planning the same again is a no-op; other experiments are refused.
    ok(&[
        "sweep",
        "plan",
        &f.a,
        &f.b,
        "-o",
        &sweep,
        "--paths-per-task",
        "2",
    ]);
    let e = common::fails(&["sweep", "plan", &f.a, "-o", &sweep, "--paths-per-task", "2"]);
    assert!(
        e.contains("was planned for other experiments") && e.contains("experiment `b` missing"),
        "{e}"
    );

    // Task 5 (experiment b, paths 2..4) is killed with SIGKILL while it runs.
    let mut child = Command::new(env!("CARGO_BIN_EXE_loci"))
        .args(["sweep", "task", &sweep, "--index", "5"])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let t0 = Instant::now();
    while partial_of(&sweep, "b", "2-4").is_none() {
        assert!(
            t0.elapsed() < Duration::from_secs(60),
            "task 5 never started"
        );
        std::thread::sleep(Duration::from_millis(5));
    }
    assert_eq!(state_of(&status_json(&sweep, &[]), 5), "running");
    child.kill().unwrap();
    child.wait().unwrap();
    let s = status_json(&sweep, &[]);
    assert_eq!(state_of(&s, 5), "failed", "{s:#}");
    assert!(
        s["tasks"][5]["detail"]
            .as_str()
            .unwrap()
            .contains("interrupted"),
        "{s:#}"
    );
    assert_eq!(state_of(&s, 0), "pending");
    assert!(!Path::new(&sweep).join("tasks/b/2-4").exists());

    // Every other task, one process each; a second run of a complete task is skipped.
    for i in [0, 1, 2, 3, 4, 6, 7] {
        ok(&["sweep", "task", &sweep, "--index", &i.to_string()]);
    }
    let again = ok(&["sweep", "task", &sweep, "--index", "0"]);
    assert!(String::from_utf8_lossy(&again.stderr).contains("already complete"));
    let s = status_json(&sweep, &[]);
    assert_eq!(s["counts"]["done"], 7, "{s:#}");
    assert_eq!(s["counts"]["failed"], 1, "{s:#}");

    // An incomplete sweep is not merged, unless --partial (which says so).
    let e = common::fails(&["sweep", "merge", &sweep, "-o", &f.p("early")]);
    assert!(
        e.contains("1 of 8 tasks are not complete") && e.contains("task 5 (b paths 2..4)"),
        "{e}"
    );
    ok(&["sweep", "merge", &sweep, "-o", &f.p("early"), "--partial"]);
    let partial: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(f.p("early/b/summary.json")).unwrap())
            .unwrap();
    assert_eq!(partial["paths"], 6);
    assert_eq!(partial["partial"]["missing_tasks"], serde_json::json!([5]));
    assert_eq!(partial["partial"]["missing_paths"], 2);

    // --only-failed reruns task 5 and nothing else.
    let done_before = mtime(&Path::new(&sweep).join("tasks/a/0-2/DONE.json"));
    ok(&[
        "sweep",
        "submit",
        &sweep,
        "--local",
        "--only-failed",
        "--jobs",
        "2",
    ]);
    let logs: Vec<String> = std::fs::read_dir(Path::new(&sweep).join("logs"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert_eq!(logs, ["task-5-local.log"]);
    assert_eq!(
        done_before,
        mtime(&Path::new(&sweep).join("tasks/a/0-2/DONE.json"))
    );
    assert_eq!(status_json(&sweep, &[])["counts"]["done"], 8);
    ok(&["sweep", "merge", &sweep, "-o", &f.p("results")]);
    assert_merge_equals_local(&f, &f.p("results"));

    // A second sweep of the same experiments in another folder, all tasks at once with
    // two processes: the same results, and the first sweep untouched.
    let sweep2 = f.p("sweep2");
    ok(&[
        "sweep",
        "plan",
        &f.a,
        &f.b,
        "-o",
        &sweep2,
        "--paths-per-task",
        "3",
    ]);
    ok(&["sweep", "submit", &sweep2, "--local", "--jobs", "2"]);
    ok(&["sweep", "merge", &sweep2, "-o", &f.p("results2")]);
    assert_merge_equals_local(&f, &f.p("results2"));
    assert_eq!(
        done_before,
        mtime(&Path::new(&sweep).join("tasks/a/0-2/DONE.json"))
    );

    // A changed experiment is refused at task time (exit 2), and status says why.
    let text = std::fs::read_to_string(&f.a).unwrap();
    std::fs::write(&f.a, text.replace("tag-similarity", "coarse")).unwrap();
    std::fs::remove_dir_all(Path::new(&sweep).join("tasks/a/2-4")).unwrap();
    let out = loci(&["sweep", "task", &sweep, "--index", "1"]);
    assert_eq!(out.status.code(), Some(2));
    let e = String::from_utf8_lossy(&out.stderr);
    assert!(e.contains("experiment `a` changed since planning"), "{e}");
    let s = status_json(&sweep, &[]);
    assert_eq!(state_of(&s, 1), "failed");
    assert!(
        s["tasks"][1]["detail"]
            .as_str()
            .unwrap()
            .starts_with("exit 2: experiment `a` changed"),
        "{s:#}"
    );
    std::fs::write(&f.a, text).unwrap();

    // Bad indices and another version's manifest are refused with exit 2.
    let out = loci(&["sweep", "task", &sweep, "--index", "8"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("task index 8 is out of range"));
    let out = loci(&["sweep", "task", &sweep]);
    assert_eq!(out.status.code(), Some(2));
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("no --index and no $SLURM_ARRAY_TASK_ID")
    );
    let mpath = Path::new(&sweep2).join("manifest.json");
    let mtext = std::fs::read_to_string(&mpath).unwrap();
    std::fs::write(
        &mpath,
        mtext.replace(
            &format!("\"loci_version\": \"{}\"", env!("CARGO_PKG_VERSION")),
            "\"loci_version\": \"0.0.1\"",
        ),
    )
    .unwrap();
    let out = loci(&["sweep", "task", &sweep2, "--index", "0"]);
    assert_eq!(out.status.code(), Some(2));
    let e = String::from_utf8_lossy(&out.stderr);
    assert!(
        e.contains("planned by loci 0.0.1") && e.contains("re-plan"),
        "{e}"
    );
    let e = common::fails(&["sweep", "status", &sweep2]);
    assert!(e.contains("planned by loci 0.0.1"), "{e}");
}

#[test]
fn submit_writes_one_job_array_and_reports_a_missing_or_failing_sbatch() {
    let dir = tempfile::tempdir().unwrap();
    let p = |n: &str| dir.path().join(n).display().to_string();
    let (map, paths) = common::helsinki_map_and_paths(dir.path(), 5, 300.0, 2);
    let exp = p("odo.lua");
    std::fs::write(
        &exp,
        format!(
            r#"return {{ map = "{map}", paths = "{paths}", output = "{}" }}"#,
            p("o")
        ),
    )
    .unwrap();
    let sweep = p("s");
    ok(&["sweep", "plan", &exp, "-o", &sweep, "--paths-per-task", "2"]);
    let out = ok(&[
        "sweep",
        "submit",
        &sweep,
        "--slurm",
        "--dry-run",
        "--partition",
        "short",
        "--time",
        "00:20:00",
        "--cpus-per-task",
        "4",
        "--mem",
        "2G",
        "--max-parallel",
        "2",
    ]);
    let script = std::fs::read_to_string(Path::new(&sweep).join("slurm.sbatch")).unwrap();
    assert_eq!(String::from_utf8_lossy(&out.stdout), script);
    let sweep_abs = Path::new(&sweep).canonicalize().unwrap();
    for line in [
        "#SBATCH --array=0-2%2".to_owned(),
        format!(
            "#SBATCH --output={}/logs/task-%a-job-%A.log",
            sweep_abs.display()
        ),
        "#SBATCH --partition=short".to_owned(),
        "#SBATCH --time=00:20:00".to_owned(),
        "#SBATCH --cpus-per-task=4".to_owned(),
        "#SBATCH --mem=2G".to_owned(),
    ] {
        assert!(script.lines().any(|l| l == line), "{line} not in\n{script}");
    }
    assert!(!Path::new(&sweep).join("jobs.json").exists());
    let run = |env: (&str, &str)| {
        Command::new(env!("CARGO_BIN_EXE_loci"))
            .args(["sweep", "submit", &sweep, "--slurm"])
            .env(env.0, env.1)
            .output()
            .unwrap()
    };
    let out = run(("LOCI_SBATCH", "/nonexistent/sbatch"));
    assert_eq!(out.status.code(), Some(1));
    let e = String::from_utf8_lossy(&out.stderr);
    assert!(
        e.contains("cannot run `/nonexistent/sbatch`") && e.contains("--local"),
        "{e}"
    );
    let fake = p("sbatch");
    std::fs::write(
        &fake,
        "#!/bin/sh\necho 'sbatch: error: invalid partition specified: short' >&2\nexit 1\n",
    )
    .unwrap();
    Command::new("chmod").args(["+x", &fake]).status().unwrap();
    let out = run(("LOCI_SBATCH", &fake));
    assert_eq!(out.status.code(), Some(1));
    let e = String::from_utf8_lossy(&out.stderr);
    assert!(
        e.contains("failed") && e.contains("invalid partition specified: short"),
        "{e}"
    );
    assert!(!Path::new(&sweep).join("jobs.json").exists());
    // Issue 28 item 5: an sbatch that finds no configuration is explained.
    let fake_noconf = p("sbatch-noconf");
    std::fs::write(
        &fake_noconf,
        "#!/bin/sh\necho 'sbatch: error: resolve_ctls_from_dns_srv: res_nsearch error: Unknown host' >&2\necho 'sbatch: error: fetch_config: DNS SRV lookup failed' >&2\necho 'sbatch: error: _establish_config_source: failed to fetch config' >&2\necho 'sbatch: fatal: Could not establish a configuration source' >&2\nexit 1\n",
    )
    .unwrap();
    Command::new("chmod")
        .args(["+x", &fake_noconf])
        .status()
        .unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_loci"))
        .args(["sweep", "submit", &sweep, "--slurm"])
        .env("LOCI_SBATCH", &fake_noconf)
        .env_remove("SLURM_CONF")
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let e = String::from_utf8_lossy(&out.stderr);
    assert!(
        e.contains("SLURM_CONF is not set") && e.contains("eval \"$(scripts/slurm-local.sh up)\""),
        "{e}"
    );
    // Bad option values never reach the script.
    let e = common::fails(&[
        "sweep",
        "submit",
        &sweep,
        "--slurm",
        "--dry-run",
        "--time",
        "soon",
    ]);
    assert!(e.contains("--time \"soon\""), "{e}");
    let e = common::fails(&[
        "sweep",
        "submit",
        &sweep,
        "--slurm",
        "--dry-run",
        "--partition",
        "a b",
    ]);
    assert!(e.contains("--partition"), "{e}");
}

/// Starts the single-node cluster of scripts/slurm-local.sh; stops it when dropped.
struct Cluster {
    dir: PathBuf,
    conf: String,
}

impl Cluster {
    fn up(dir: PathBuf) -> Cluster {
        let out = Command::new("bash")
            .arg("scripts/slurm-local.sh")
            .arg("up")
            .arg(&dir)
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "slurm-local.sh up: {}{}",
            String::from_utf8_lossy(&out.stderr),
            std::fs::read_to_string(dir.join("log/slurmctld.log")).unwrap_or_default()
        );
        let conf = dir.join("slurm.conf").display().to_string();
        Cluster { dir, conf }
    }
}

impl Drop for Cluster {
    fn drop(&mut self) {
        let _ = Command::new("bash")
            .arg("scripts/slurm-local.sh")
            .arg("down")
            .arg(&self.dir)
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .output();
    }
}

fn slurm_installed() -> bool {
    ["sbatch", "slurmctld", "munged"].iter().all(|b| {
        Command::new("sh")
            .args(["-c", &format!("command -v {b} || test -x /usr/sbin/{b}")])
            .stdout(Stdio::null())
            .status()
            .is_ok_and(|s| s.success())
    })
}

#[test]
fn a_sweep_on_a_real_slurm_cluster_survives_scancel_and_merges_to_the_local_runs() {
    if !slurm_installed() {
        // CI installs Slurm and sets LOCI_REQUIRE_SLURM=1, so there this cannot be skipped.
        assert!(
            std::env::var("LOCI_REQUIRE_SLURM").is_err(),
            "LOCI_REQUIRE_SLURM is set but slurm-wlm/munge are not installed"
        );
        eprintln!(
            "skipped: slurm-wlm and munge are not installed (apt-get install -y slurm-wlm munge)"
        );
        return;
    }
    let f = fixture();
    let cluster = Cluster::up(f.dir.path().join("cluster"));
    let env = [("SLURM_CONF", cluster.conf.as_str())];
    let sweep = f.p("sweep");
    ok(&[
        "sweep",
        "plan",
        &f.a,
        &f.b,
        "-o",
        &sweep,
        "--paths-per-task",
        "2",
    ]);
    let slurm = |args: &[&str]| {
        let mut c = Command::new(env!("CARGO_BIN_EXE_loci"));
        c.args(args)
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .env("SLURM_CONF", &cluster.conf);
        let out = c.output().unwrap();
        assert!(
            out.status.success(),
            "loci {args:?}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        String::from_utf8_lossy(&out.stdout).trim().to_owned()
    };
    let job = slurm(&[
        "sweep",
        "submit",
        &sweep,
        "--slurm",
        "--cpus-per-task",
        "1",
        "--max-parallel",
        "2",
        "--time",
        "00:10:00",
        "--mem",
        "1G",
    ]);
    assert!(job.bytes().all(|b| b.is_ascii_digit()), "job id {job:?}");
    // Cancel experiment b's task 6 (paths 4..6) once it runs.
    let t0 = Instant::now();
    while partial_of(&sweep, "b", "4-6").is_none() {
        assert!(
            t0.elapsed() < Duration::from_secs(120),
            "task 6 never started: {:#}",
            status_json(&sweep, &env)
        );
        std::thread::sleep(Duration::from_millis(10));
    }
    let st = Command::new("scancel")
        .arg(format!("{job}_6"))
        .env("SLURM_CONF", &cluster.conf)
        .status()
        .unwrap();
    assert!(st.success());
    // Wait for the rest of the array.
    let t0 = Instant::now();
    let s = loop {
        let s = status_json(&sweep, &env);
        if s["counts"]["running"] == 0 && s["counts"]["pending"] == 0 {
            break s;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(240),
            "the array did not finish: {s:#}"
        );
        std::thread::sleep(Duration::from_millis(250));
    };
    assert_eq!(s["counts"]["done"], 7, "{s:#}");
    assert_eq!(state_of(&s, 6), "failed", "{s:#}");
    assert!(Path::new(&sweep).join("logs").read_dir().unwrap().count() >= 7);
    // Resubmit only the cancelled task.
    let job2 = slurm(&[
        "sweep",
        "submit",
        &sweep,
        "--slurm",
        "--only-failed",
        "--cpus-per-task",
        "1",
    ]);
    let jobs: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(Path::new(&sweep).join("jobs.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(jobs[1]["job_id"], job2.as_str());
    assert_eq!(jobs[1]["indices"], serde_json::json!([6]));
    let t0 = Instant::now();
    while status_json(&sweep, &env)["counts"]["done"] != 8 {
        assert!(
            t0.elapsed() < Duration::from_secs(120),
            "{:#}",
            status_json(&sweep, &env)
        );
        std::thread::sleep(Duration::from_millis(250));
    }
    let log = Path::new(&sweep).join(format!("logs/task-6-job-{job2}.log"));
    assert!(log.exists(), "{} missing", log.display());
    let text = slurm(&["sweep", "status", &sweep]);
    assert!(
        text.contains("a\t4\t0\t0\t0") && text.contains("b\t4\t0\t0\t0"),
        "{text}"
    );
    ok(&["sweep", "merge", &sweep, "-o", &f.p("results")]);
    assert_merge_equals_local(&f, &f.p("results"));
    drop(cluster);
}
