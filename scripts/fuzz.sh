#!/usr/bin/env bash
# Fuzzes every parser of outside input (the cargo-fuzz targets of fuzz/, one per parser).
#   bash scripts/fuzz.sh [SECONDS_PER_TARGET] [TARGET...]     # default: 600 s, every target
# Needs nightly Rust (cargo-fuzz is installed when missing). Each target's working corpus is
# fuzz/corpus/<target> (git-ignored), seeded from the committed fuzz/seeds/<target>; crashes land
# in fuzz/artifacts/<target>. Prints one line per target and exits 1 if any target crashed.
# Runs under `nice -n 15` (GLASS_FUZZ_NICE) so that training on the same machine keeps priority;
# with the kernel's autogroup scheduling (each terminal session is one group and nice only ranks
# threads inside a group) the group of this script is niced too.
# The builds go where cargo-fuzz puts them: target/<host triple>/release (not target/release).
set -uo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
source scripts/env.sh
glass_need_rust || exit 2

seconds="${1:-600}"
shift $(( $# > 0 ? 1 : 0 ))
all_targets=(ply npy pickle_metadata pose_text intrinsics_text depth_png xyz config_toml checkpoint_header)
targets=("$@")
[ ${#targets[@]} -gt 0 ] || targets=("${all_targets[@]}")
# config_toml and checkpoint_header call into glass-model, hence libtorch (LD_LIBRARY_PATH of
# glass_need_torch). They run under AddressSanitizer like the others: checked with libtorch
# 2.13.0 (torch wheel) and nightly Rust, ASan and libtorch_cpu.so load together without
# complaint. Should a future libtorch conflict with ASan, run those two with `-s none`
# (libFuzzer still catches panics, hangs and -malloc_limit_mb; the parsers are safe Rust).

if ! rustup toolchain list | grep -q '^nightly'; then
    glass_say "cargo-fuzz needs nightly Rust: rustup toolchain install nightly"
    exit 2
fi
if ! cargo fuzz --version >/dev/null 2>&1; then
    glass_say "installing cargo-fuzz"
    cargo install cargo-fuzz --locked || exit 2
fi
# Every target builds the whole glass-fuzz package, which depends on glass-model: torch-sys's
# build script needs the libtorch of glass_need_torch even for the targets that do not use it.
glass_need_torch || exit 2

if [ -w /proc/self/autogroup ]; then echo "${GLASS_FUZZ_NICE:-15}" > /proc/self/autogroup 2>/dev/null || true; fi

failed=0
summary=()
for t in "${targets[@]}"; do
    mkdir -p "fuzz/corpus/$t" "fuzz/artifacts/$t"
    cp -n fuzz/seeds/"$t"/* "fuzz/corpus/$t/" 2>/dev/null || true
    log="fuzz/artifacts/$t/fuzz.log"
    before=$(find "fuzz/artifacts/$t" -type f \( -name 'crash-*' -o -name 'timeout-*' -o -name 'oom-*' -o -name 'leak-*' \) | wc -l)
    echo "== fuzz $t for $seconds s (log: $log)"
    nice -n "${GLASS_FUZZ_NICE:-15}" cargo +nightly fuzz run "$t" "fuzz/corpus/$t" -- \
        -max_total_time="$seconds" -rss_limit_mb=2048 -malloc_limit_mb=1024 -timeout=10 \
        -print_final_stats=1 >"$log" 2>&1
    rc=$?
    after=$(find "fuzz/artifacts/$t" -type f \( -name 'crash-*' -o -name 'timeout-*' -o -name 'oom-*' -o -name 'leak-*' \) | wc -l)
    execs=$(grep -o 'stat::number_of_executed_units: *[0-9]*' "$log" | tail -1 | grep -o '[0-9]*$')
    found=$(( after - before ))
    if [ "$rc" -ne 0 ] || [ "$found" -gt 0 ]; then
        failed=1
        line="$t: FAILED (exit $rc), ${execs:-?} executions, $found new crash/timeout/oom inputs in fuzz/artifacts/$t"
        tail -n 30 "$log"
    else
        line="$t: ok, ${execs:-?} executions in $seconds s, 0 crashes"
    fi
    echo "$line"
    summary+=("$line")
done
echo "== fuzz summary"
printf '%s\n' "${summary[@]}"
exit "$failed"
