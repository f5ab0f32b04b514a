#!/usr/bin/env bash
# Mutation testing: plants representative bugs in the shaders, the reference and the shared
# code one at a time, runs the test binaries that should catch each, and prints which survive
# (a markdown table, also written to $VKVOL_MUTANTS_DIR/mutants.md).
#
#   tests/mutants.sh                      # every mutant below
#   tests/mutants.sh lut-098 lut-bake-i   # only these
#
# It never touches the working tree: it copies the files git knows (tracked, and untracked ones
# it does not ignore) to $VKVOL_MUTANTS_DIR/tree (default /tmp/vkvol-mutants/tree) and builds
# there with its own target folder (seeded once from ./target, so only vkvol rebuilds). Each
# mutant is a sed patch that must change its file (a pattern the code no longer contains is
# reported as "not applied", never as caught); the file is restored right after the run.
# Shader mutants need no extra step: build.rs compiles glsl/ on every build.
#
# Needs what the GPU tests need (a Vulkan device, lavapipe in CI, validation layers); no
# display. Slow: each mutant is a release rebuild of the library and its test binaries.
set -euo pipefail

repo=$(cd "$(dirname "$0")/.." && pwd)
work=${VKVOL_MUTANTS_DIR:-/tmp/vkvol-mutants}
tree=$work/tree
export CARGO_TARGET_DIR=$work/target
# Small edits, many rebuilds: incremental compilation pays off here.
export CARGO_PROFILE_RELEASE_INCREMENTAL=true
mkdir -p "$work"
rm -rf "$tree"
mkdir -p "$tree"
# -m: the copies get the current time, newer than anything in the target folder, so the
# baseline rebuilds vkvol from them whatever an earlier run left there.
(cd "$repo" && git ls-files -z --cached --others --exclude-standard |
  tar --null --ignore-failed-read -T - -cf -) | tar -C "$tree" -xmf -
if [ ! -d "$CARGO_TARGET_DIR" ] && [ -d "$repo/target" ]; then
  cp -a "$repo/target" "$CARGO_TARGET_DIR"
fi
cd "$tree"

# name | what the bug is (first line of a mutant only) | test binaries | file | sed script
# A mutant may span several lines (one file each); they share its name.
MUTANTS='
lut-098 | LUT read at 0.98 d: shader, and Lut::sample (the reference and the pre-integration table) | truths gpu_dvr gpu_study | glsl/common.glsl | s#textureLod(sampler1D(lut_tex, linear_clamp), d, 0.0)#textureLod(sampler1D(lut_tex, linear_clamp), 0.98 * d, 0.0)#
lut-098 | | | src/transfer.rs | s#let x = (d \* n as f64 - 0.5)#let x = (0.98 * d * n as f64 - 0.5)#
lut-bake-i | LUT entry i baked at i / N, not (i + 0.5) / N (shared by GPU upload and reference) | truths gpu_dvr | src/transfer.rs | s#self.eval((i as f64 + 0.5) / LUT_SIZE as f64)#self.eval(i as f64 / LUT_SIZE as f64)#
step-range | the range check on render.step removed | scene_ranges scene_errors | src/scene/validate.rs | /in_range("render.step"/d
no-transmittance | shader composites colour without the (1 - A) factor | truths gpu_dvr | glsl/dvr.comp | s#acc += (1.0 - alpha) \* c.rgb \* a;#acc += c.rgb * a;#
oc-inverted | opacity correction exponent ref / step instead of step / ref (GPU parameters and reference) | truths gpu_dvr | src/render/params.rs | s#r.step / oc.reference_step#oc.reference_step / r.step#
oc-inverted | | | src/reference/mod.rs | s#powf(r.step / oc.reference_step)#powf(oc.reference_step / r.step)#
no-background | output rule drops the (1 - A) background term (shader and reference) | truths gpu_dvr | glsl/common.glsl | s#vec3 rgb = c \* p.intensity \* p.color.rgb + (1.0 - a) \* p.background.rgb;#vec3 rgb = c * p.intensity * p.color.rgb;#
no-background | | | src/reference/mod.rs | s#r.color\[i\] + (1.0 - a) \* bg\[i\])#r.color[i])#
lut-half-texel | shader reads the LUT half a texel high (d + 0.5 / N) | truths gpu_dvr | glsl/common.glsl | s#textureLod(sampler1D(lut_tex, linear_clamp), d, 0.0)#textureLod(sampler1D(lut_tex, linear_clamp), d + 0.5 / 256.0, 0.0)#
iso-bisect | iso refinement moves the front end on a miss too (keeps the wrong half) | truths gpu_iso | glsl/iso.comp | s#            t_lo = t_mid;#            t_hit = t_mid;#
jitter-const | interleaved-gradient-noise constant 52.98 -> 42.98 (shader and reference) | truths gpu_dvr gpu_study | glsl/common.glsl | s#fract(52.9829189 \*#fract(42.9829189 *#
jitter-const | | | src/scene/camera.rs | s#fract(52.982_918_9 \*#fract(42.982_918_9 *#
preint-grid | pre-integration table entry i at density i / n, not i / (n - 1) (shared table) | truths gpu_study | src/transfer/preint.rs | s#i as f64 / (n - 1) as f64#i as f64 / n as f64#
early-strict | early termination at A > limit, not A >= limit (shader and reference) | truths gpu_dvr | glsl/dvr.comp | s#if (alpha >= p.early_termination)#if (alpha > p.early_termination)#
early-strict | | | src/reference/mod.rs | s#alpha < r.early_termination#alpha <= r.early_termination#
ref-trilinear | reference trilinear weight flipped (w -> 1 - w) on every axis | gpu_dvr gpu_iso | src/reference/sampling.rs | s#w\[a\] = x - f;#w[a] = 1.0 - (x - f);#
'

trim() { sed -e 's/^[[:space:]]*//' -e 's/[[:space:]]*$//' <<<"$1"; }

# All mutant names in order, or the ones asked for.
names=$(grep -v '^[[:space:]]*$' <<<"$MUTANTS" | cut -d'|' -f1 | sed 's/[[:space:]]//g' | uniq)
if [ $# -gt 0 ]; then names="$*"; fi

field() { # mutant name, field number: the first non-empty value of that field
  grep -v '^[[:space:]]*$' <<<"$MUTANTS" | while IFS= read -r line; do
    [ "$(trim "$(cut -d'|' -f1 <<<"$line")")" = "$1" ] || continue
    v=$(trim "$(cut -d'|' -f"$2" <<<"$line")")
    if [ -n "$v" ]; then echo "$v"; break; fi
  done
}

run_tests() { # test binaries...; prints the failing tests, returns 1 if any failed
  local args=() t
  for t in "$@"; do args+=(--test "$t"); done
  if ! nice cargo test --release --locked "${args[@]}" --no-run >"$work/build.log" 2>&1; then
    echo "BUILD FAILED"
    return 2
  fi
  if timeout 900 nice cargo test --release --locked --no-fail-fast "${args[@]}" >"$work/test.log" 2>&1; then
    return 0
  fi
  grep -E '^    [a-z_0-9:]+$' "$work/test.log" | sed 's/^ *//' | sort -u | tr '\n' ' '
  return 1
}

all_tests=$(for n in $names; do field "$n" 3; done | tr ' ' '\n' | sort -u | tr '\n' ' ')
echo "== baseline (no mutant): $all_tests"
# shellcheck disable=SC2086
if ! failing=$(run_tests $all_tests); then
  echo "the unmutated tree fails: $failing (see $work/test.log)" >&2
  exit 1
fi

table="| mutant | bug | tests run | result | failing tests |
| --- | --- | --- | --- | --- |"
survivors=0
for name in $names; do
  what=$(field "$name" 2)
  tests=$(field "$name" 3)
  echo "== $name: $what"
  patched=()
  status=""
  while IFS= read -r line; do
    [ "$(trim "$(cut -d'|' -f1 <<<"$line")")" = "$name" ] || continue
    file=$(trim "$(cut -d'|' -f4 <<<"$line")")
    script=$(trim "$(cut -d'|' -f5- <<<"$line")")
    cp "$file" "$file.orig"
    patched+=("$file")
    sed -i -e "$script" "$file"
    if cmp -s "$file" "$file.orig"; then status="not applied ($file)"; fi
  done < <(grep -v '^[[:space:]]*$' <<<"$MUTANTS")
  if [ ${#patched[@]} -eq 0 ]; then status="unknown mutant"; fi
  failing=""
  if [ -z "$status" ]; then
    # shellcheck disable=SC2086
    if failing=$(run_tests $tests); then
      status="**survived**"
      survivors=$((survivors + 1))
    elif [ "$failing" = "BUILD FAILED" ]; then
      status="does not build"
    else
      status="caught"
    fi
  fi
  # Restored with a fresh time stamp: cargo decides freshness by mtime, and the original's
  # older stamp would let the next build keep this mutant's objects.
  for file in "${patched[@]}"; do
    mv "$file.orig" "$file"
    touch "$file"
  done
  echo "   $status $failing"
  table="$table
| \`$name\` | $what | $tests | $status | $failing |"
done

echo
echo "$table" | tee "$work/mutants.md"
echo
echo "$survivors survivor(s); table in $work/mutants.md"
