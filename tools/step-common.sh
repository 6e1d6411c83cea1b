# Sourced by tools/step-instructions and tools/step-time: builds tools/step-workload.rs as an
# example in a tree, and finds (or makes) the worktree of a reference commit, the one
# tools/bench-vs-ref uses.

# The workloads, in the order every figure is printed.
WORKLOADS="spring_open spring_closed spring_mixed spring_mixed_dbc bogie"

# build_workload DIR: builds the workload in DIR (its own target directory) and prints the
# binary's path. The example file never outlives the build, even an interrupted one.
build_workload() {
  local dir=$1 ex="$1/examples/zz_step_workload.rs"
  mkdir -p "$dir/examples"
  trap "rm -f $(printf %q "$ex")" EXIT
  cp "$STEP_ROOT/tools/step-workload.rs" "$ex"
  (cd "$dir" && CARGO_TARGET_DIR="$dir/target" cargo build -q --release --example zz_step_workload) || {
    rm -f "$ex"
    return 1
  }
  rm -f "$ex"
  echo "$dir/target/release/examples/zz_step_workload"
}

# ref_tree REF: the worktree of REF (made if missing), printed.
ref_tree() {
  local sha wt
  sha=$(git -C "$STEP_ROOT" rev-parse --short=12 "$1^{commit}")
  wt="${BENCH_REF_DIR:-/tmp/leafhil-bench-ref}/$sha"
  if [ ! -d "$wt" ]; then
    git -C "$STEP_ROOT" worktree prune
    git -C "$STEP_ROOT" worktree add --detach "$wt" "$sha" >/dev/null
  fi
  echo "$wt"
}
