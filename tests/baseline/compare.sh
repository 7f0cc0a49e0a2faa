#!/usr/bin/env bash
# The guard of a refactoring that must not move results: the data rows (every line that is not a
# `#` comment) of each trials.csv, summary.csv, fixation.csv and estimates.csv that `cradle run`
# writes for scenarios/smoke.csv and scenarios/thesis.csv, compared between two builds.
#
#   tests/baseline/compare.sh            the working tree against the commit in tests/baseline/REV
#   tests/baseline/compare.sh REV        the working tree against REV
#   tests/baseline/compare.sh --digests  the working tree against tests/baseline/digests.txt, the
#                                        SHA-256 of REV's data rows recorded when REV was made
#   tests/baseline/compare.sh --record   print the working tree's digests (what digests.txt holds)
#
# REV is built in a git worktree under a temporary directory (a full release build, minutes); the
# working tree must have been built with `make fmus`. The digests are of one machine's run: a
# library that picks its kernels by CPU (nalgebra's matrixmultiply) may give other bits on another
# CPU, so on a new machine compare against REV, which runs both builds on the same CPU.
# Exit status: 0 when every file agrees, 1 when one differs or is missing, 2 on a usage error.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
root="$(cd "$here/../.." && pwd)"
tables=(smoke thesis)
files=(trials.csv summary.csv fixation.csv estimates.csv)

# digests DIR: one line per result file under DIR/<table>/<scenario>/: path, SHA-256, data rows.
digests() {
  local dir="$1" t f p
  for t in "${tables[@]}"; do
    for p in $(cd "$dir/$t" && ls -d */ | sort); do
      for f in "${files[@]}"; do
        if [[ -f "$dir/$t/$p$f" ]]; then
          printf '%s %s %s\n' "$t/$p$f" \
            "$(grep -v '^#' "$dir/$t/$p$f" | sha256sum | cut -d' ' -f1)" \
            "$(grep -vc '^#' "$dir/$t/$p$f")"
        fi
      done
    done
  done
}

# run TREE OUT: both tables through TREE's cradle on TREE's system, into OUT/<table>.
run() {
  local tree="$1" out="$2" t
  for t in "${tables[@]}"; do
    echo "  $t.csv" >&2
    (cd "$tree" && ./target/release/cradle run --scenarios "scenarios/$t.csv" \
      --system scenarios/system.ssd --out "$out/$t" --no-plots >/dev/null)
  done
}

[[ -x "$root/target/release/cradle" && -f "$root/target/fmus/Anatomy.fmu" ]] \
  || { echo "error: build the working tree first (make fmus)" >&2; exit 2; }
work="$(mktemp -d)"
trap 'git -C "$root" worktree remove --force "$work/base" 2>/dev/null || true; rm -rf "$work"' EXIT

mode="${1:-}"
echo "running the working tree" >&2
run "$root" "$work/new"
digests "$work/new" > "$work/new.txt"
case "$mode" in
  --record) cat "$work/new.txt"; exit 0 ;;
  --digests) grep -v '^#' "$here/digests.txt" > "$work/base.txt"; what="tests/baseline/digests.txt" ;;
  -*) echo "error: unknown option $mode (see the head of $0)" >&2; exit 2 ;;
  *)
    rev="${mode:-$(cat "$here/REV")}"
    echo "building $rev in a worktree (a full release build)" >&2
    git -C "$root" worktree add --detach "$work/base" "$rev" >/dev/null
    make -C "$work/base" fmus >"$work/base-build.log" 2>&1 \
      || { echo "error: building $rev failed, see its log:" >&2; tail -20 "$work/base-build.log" >&2; exit 1; }
    echo "running $rev" >&2
    run "$work/base" "$work/old"
    digests "$work/old" > "$work/base.txt"
    what="$rev"
    ;;
esac
if diff <(cut -d' ' -f1,2 "$work/base.txt") <(cut -d' ' -f1,2 "$work/new.txt") > "$work/diff"; then
  echo "identical: $(wc -l < "$work/new.txt") result files of ${tables[*]} agree with $what in every data row"
else
  echo "DIFFERENT from $what (< $what, > working tree):"
  cat "$work/diff"
  exit 1
fi
