//! Helpers of the experiment runner's tests: a repository in a temporary directory (the real
//! configs copied in) and a stand-in `huge` that writes a plausible run directory.
#![allow(dead_code)]

use std::os::unix::fs::PermissionsExt;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use huge_experiment::{run_experiment, ExperimentOptions, Mode, Outcome};

/// A stand-in for `huge run CONFIG --seed S --run-dir DIR [--lockstep] --set K=V ...`.
///
/// Its control directory is its own: it appends one line per invocation to
/// `invocations.log` (`<algorithm>-<seed> CONFIG DIR lockstep=yes|no timesteps=N`), touches
/// `started-<id>`, refuses a non-empty run directory (as `huge run` does), and writes
/// `metrics.csv` and `summary.json` whose numbers follow from the algorithm and the seed
/// (huge: solved at 2000 steps with 80 labels, final distance 0.0<seed>; anything else: not
/// solved, final distance 1.<seed>). Files in the control directory steer one cell `<id>`:
/// `hang-<id>` (write half the metrics and the pid to `pid-<id>`, then sleep for a minute;
/// deaf to SIGTERM if `deaf-<id>` is there too),
/// `fail-<id>` (half the metrics, then exit 3), `wait-<id>` (holding another id: wait up to
/// 20 s until that cell has started, else exit 5), `interrupt-<id>` (write everything, then
/// say what `huge run` says when Ctrl-C stopped it, and exit 0 as it does) and `delay`
/// (seconds to sleep before finishing, any cell). `running/` and `concurrency.log` record how many
/// ran at once (`concurrent N pipelines P`: N cells running as one started, P of them multi-process).
const STAND_IN: &str = r#"#!/bin/sh
ctl=$(cd "$(dirname "$0")" && pwd)
[ "$1" = run ] || { echo "stand-in: expected 'run', got '$1'" >&2; exit 64; }
config=$2
shift 2
seed=; dir=; alg=huge; lockstep=no; timesteps=
while [ $# -gt 0 ]; do
  case $1 in
    --seed) seed=$2; shift 2 ;;
    --run-dir) dir=$2; shift 2 ;;
    --lockstep) lockstep=yes; shift ;;
    --set)
      case $2 in
        run.algorithm=*) alg=${2#run.algorithm=} ;;
        run.timesteps=*) timesteps=${2#run.timesteps=} ;;
      esac
      shift 2 ;;
    *) echo "stand-in: unexpected argument '$1'" >&2; exit 64 ;;
  esac
done
id=$alg-$seed
echo "$id $config $dir lockstep=$lockstep timesteps=$timesteps" >> "$ctl/invocations.log"
touch "$ctl/started-$id"
if [ -d "$dir" ] && [ -n "$(ls -A "$dir")" ]; then
  echo "run directory $dir already exists and is not empty" >&2
  exit 1
fi
mkdir -p "$dir" "$ctl/running"
echo "$lockstep" > "$ctl/running/$id"
echo "concurrent $(ls "$ctl/running" | wc -l) pipelines $(grep -l no "$ctl"/running/* | wc -l)" >> "$ctl/concurrency.log"
if [ "$alg" = huge ]; then
  mid=0.5; final_s=1; final_d=0.0$seed; best_d=$final_d; labels=80
  to='{ "threshold": 0.9, "timesteps": 2000, "episodes": 40, "labels": 80, "wall_s": 10.0 }'
else
  mid=0; final_s=0; final_d=1.$seed; best_d=0.8; labels=0; to=null
fi
printf 'timesteps,episodes,labels,eval_success,eval_distance,robust_success,robust_distance,wall_s\n0,0,0,0,1.5,0,1.5,0.5\n1000,20,%s,%s,0.8,%s,0.8,5\n' $((labels / 2)) $mid $mid > "$dir/metrics.csv"
if [ -e "$ctl/hang-$id" ]; then
  # Deaf before the pid is out: the test kills the runner (whose death sends SIGTERM) as soon
  # as it reads the pid. An ignored signal stays ignored across exec.
  [ -e "$ctl/deaf-$id" ] && trap '' TERM
  echo $$ > "$ctl/pid-$id"
  exec sleep 60
fi
if [ -e "$ctl/fail-$id" ]; then
  echo "stand-in: failing $id on purpose" >&2
  rm -f "$ctl/running/$id"
  exit 3
fi
if [ -e "$ctl/wait-$id" ]; then
  other=$(cat "$ctl/wait-$id")
  n=0
  while [ ! -e "$ctl/started-$other" ]; do
    n=$((n + 1))
    if [ $n -gt 200 ]; then
      echo "stand-in: $other never started while $id ran" >&2
      rm -f "$ctl/running/$id"
      exit 5
    fi
    sleep 0.1
  done
fi
[ -e "$ctl/delay" ] && sleep "$(cat "$ctl/delay")"
printf '2000,40,%s,%s,%s,%s,%s,10\n' $labels $final_s $final_d $final_s $final_d >> "$dir/metrics.csv"
cat > "$dir/.summary.tmp" <<JSON
{
  "run_name": "s$seed",
  "env_name": "four_rooms",
  "algorithm": "$alg",
  "seed": $seed,
  "timesteps": 2000,
  "episodes": 40,
  "labels": $labels,
  "final_eval_success": $final_s,
  "final_eval_distance": $final_d,
  "best_eval_success": $final_s,
  "best_eval_distance": $best_d,
  "final_robust_success": $final_s,
  "final_robust_distance": $final_d,
  "best_robust_success": $final_s,
  "wall_s": 10.5,
  "success_threshold": 0.9,
  "solved": $to,
  "paper_success": $to
}
JSON
mv "$dir/.summary.tmp" "$dir/summary.json"
if [ -e "$ctl/interrupt-$id" ]; then
  echo "(interrupted before the budget; everything up to the last episode is saved)"
  rm -f "$ctl/running/$id"
  exit 0
fi
echo "stand-in: $id done"
rm -f "$ctl/running/$id"
exit 0
"#;

/// A repository root in a temporary directory: `configs/four_rooms.toml` and
/// `configs/maze.toml` (copies of the real ones), `configs/experiments/`, and the stand-in
/// `huge` in its own control directory `ctl/`.
pub struct Repo {
    pub dir: tempfile::TempDir,
    pub huge: PathBuf,
    pub ctl: PathBuf,
}

impl Repo {
    pub fn new() -> Repo {
        let dir = tempfile::tempdir().unwrap();
        let real = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs");
        std::fs::create_dir_all(dir.path().join("configs/experiments")).unwrap();
        for name in ["four_rooms.toml", "maze.toml"] {
            std::fs::copy(real.join(name), dir.path().join("configs").join(name)).unwrap();
        }
        let ctl = dir.path().join("ctl");
        std::fs::create_dir_all(&ctl).unwrap();
        let huge = ctl.join("huge");
        std::fs::write(&huge, STAND_IN).unwrap();
        std::fs::set_permissions(&huge, std::fs::Permissions::from_mode(0o755)).unwrap();
        Repo { dir, huge, ctl }
    }

    pub fn root(&self) -> &Path {
        self.dir.path()
    }

    /// Writes `configs/experiments/<name>.toml`.
    pub fn experiment(&self, name: &str, text: &str) -> PathBuf {
        let path = self.root().join(format!("configs/experiments/{name}.toml"));
        std::fs::write(&path, text).unwrap();
        path
    }

    /// A control file of the stand-in.
    pub fn control(&self, name: &str, text: &str) {
        std::fs::write(self.ctl.join(name), text).unwrap();
    }

    pub fn uncontrol(&self, name: &str) {
        std::fs::remove_file(self.ctl.join(name)).unwrap();
    }

    /// One line per invocation of the stand-in so far.
    pub fn invocations(&self) -> Vec<String> {
        std::fs::read_to_string(self.ctl.join("invocations.log"))
            .unwrap_or_default()
            .lines()
            .map(str::to_owned)
            .collect()
    }

    /// The ids (`<algorithm>-<seed>`) of the invocations so far, in order.
    pub fn invoked_ids(&self) -> Vec<String> {
        self.invocations()
            .iter()
            .map(|l| l.split(' ').next().unwrap().to_owned())
            .collect()
    }

    pub fn options(&self, file: &Path, mode: Mode, jobs: usize) -> ExperimentOptions {
        ExperimentOptions {
            file: file.to_owned(),
            out: None,
            jobs,
            mode,
            huge: self.huge.clone(),
        }
    }

    /// The default output directory of experiment `name`.
    pub fn out(&self, name: &str) -> PathBuf {
        self.root().join("runs/experiments").join(name)
    }
}

/// Runs the entry function; returns its result and what it wrote to stdout.
pub fn run(options: &ExperimentOptions) -> (anyhow::Result<Outcome>, String) {
    let mut stdout = Vec::new();
    let result = run_experiment(options, &mut stdout);
    (result, String::from_utf8(stdout).unwrap())
}

/// Waits (sleeping 20 ms between looks) until `f` gives a value, or panics after `limit`.
pub fn wait_for<T>(what: &str, limit: Duration, mut f: impl FnMut() -> Option<T>) -> T {
    let start = Instant::now();
    loop {
        if let Some(v) = f() {
            return v;
        }
        assert!(
            start.elapsed() < limit,
            "gave up after {limit:?} waiting for {what}"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Whether a process exists and is not a zombie.
pub fn alive(pid: u32) -> bool {
    match std::fs::read_to_string(format!("/proc/{pid}/stat")) {
        // The state is the field after the command name, which is in parentheses.
        Ok(stat) => stat
            .rsplit_once(')')
            .map(|(_, rest)| !rest.trim_start().starts_with('Z'))
            .unwrap_or(false),
        Err(_) => false,
    }
}
