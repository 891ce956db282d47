#!/usr/bin/env bash
# Runs a long recompute as a list of small parts on a workstation, in one or more lanes
# (one process per lane), so that it can be stopped and continued across sessions, and
# so that finished parts can be kept (committed) when the machine itself is not kept.
#
#   scripts/run-parts.sh <parts.txt> <work-dir> <lane> [store-dir]
#   nohup nice scripts/run-parts.sh scripts/example-parts.txt /tmp/parts 1 reports/examples/recompute &
#   nohup nice scripts/run-parts.sh scripts/example-parts.txt /tmp/parts 2 reports/examples/recompute &
#   scripts/run-parts.sh scripts/example-parts.txt /tmp/parts status reports/examples/recompute
#   scripts/run-parts.sh scripts/example-parts.txt /tmp/parts land reports/examples/recompute protocols/campus.toml reports/examples/campus
#
# Each line of parts.txt is `<protocol.toml> <seeds> <methods> <name> [minutes]` (seeds
# and methods comma-separated, as `bench run --seeds/--methods` take them; minutes, the
# part's expected wall time on one core; `#` starts a comment). A lane takes the next part
# that is neither finished in <work-dir> or [store-dir] nor taken by another lane (a lock
# directory <work-dir>/.lock-<name>) and, when DEADLINE is set (anything `date -d` reads,
# e.g. DEADLINE=15:10), is expected to end before it (a part cut off by the machine's end
# is lost with its checkpoints, so the last hour goes to short parts; where the machine
# may be kept past a sitting, lanes started without DEADLINE at its end lose nothing that
# would not have idled: a part cut off resumes from its checkpoints, and its lock, left
# by the killed lane, is removed before lanes start again); it runs
#   bench run <protocol> --seeds <seeds> --methods <methods> --out <work-dir>/<name> --jobs 1
# with --resume when the part's directory holds an unfinished run (its checkpoints).
# A finished part (its run.toml says `status = "complete"`) is copied to [store-dir]/<name>
# as `store_part` below says: what the aggregate and the example report read, seed 0's
# per-query rows and similarity matrices only, large CSVs compressed (both read .csv.gz).
# When every part of a protocol is in, `land` (below) merges them into an example report,
# removes them from [store-dir] and comments out their lines in parts.txt (a lane stores
# every finished part of <work-dir> that the list names and [store-dir] lacks).
#
# Locks of lanes that died are stale: remove <work-dir>/.lock-* before starting lanes.
# BENCH (default target/release/bench) is the binary; every part of one recompute must be
# run by the same build (run.toml records it; `bench aggregate` lists the builds).
set -euo pipefail

PARTS=${1:?usage: run-parts.sh <parts.txt> <work-dir> <lane> [store-dir]}
WORK=${2:?usage: run-parts.sh <parts.txt> <work-dir> <lane> [store-dir]}
LANE=${3:?usage: run-parts.sh <parts.txt> <work-dir> <lane> [store-dir]}
STORE=${4:-}
BENCH=${BENCH:-target/release/bench}
export RAYON_NUM_THREADS=${RAYON_NUM_THREADS:-1}
[ -f "$PARTS" ] || { echo "run-parts: $PARTS not found" >&2; exit 1; }
mkdir -p "$WORK"
deadline=""
if [ -n "${DEADLINE:-}" ]; then
    deadline=$(date -d "$DEADLINE" +%s) || { echo "run-parts: DEADLINE=$DEADLINE is not a time" >&2; exit 1; }
fi

# The lines of PARTS that name a part (no blank line, no comment).
part_lines() { grep -v -e '^[[:space:]]*$' -e '^[[:space:]]*#' "$PARTS" || true; }

# A part is finished when its run.toml says so (the runner writes `status = "complete"` last).
finished() { grep -qs '^status = "complete"' "$1/run.toml"; }

# `status` in place of the lane: one line per part (stored, finished, started, taken by a
# lane, or to do), then per protocol and in all the expected minutes of what is not
# finished (LANES, default 2, turns them into wall time).
if [ "$LANE" = status ]; then
    done_n=0 todo_n=0 left=0
    declare -A proto_left=() proto_todo=()
    order=()
    while read -r protocol seeds methods name minutes rest; do
        [ -n "${proto_left[$protocol]+x}" ] || { proto_left[$protocol]=0; proto_todo[$protocol]=0; order+=("$protocol"); }
        if [ -n "$STORE" ] && finished "$STORE/$name"; then state=stored
        elif finished "$WORK/$name"; then state=finished
        else
            if [ -f "$WORK/$name/run.toml" ]; then state=started; else state="to do"; fi
            [ -d "$WORK/.lock-$name" ] && state="$state, taken"
            left=$((left + ${minutes:-0}))
            proto_left[$protocol]=$((proto_left[$protocol] + ${minutes:-0}))
            proto_todo[$protocol]=$((proto_todo[$protocol] + 1))
        fi
        case "$state" in stored | finished) done_n=$((done_n + 1)) ;; *) todo_n=$((todo_n + 1)) ;; esac
        printf '%-40s %s\n' "$name" "$state"
    done < <(part_lines)
    for protocol in "${order[@]}"; do
        m=${proto_left[$protocol]}
        [ "${proto_todo[$protocol]}" -gt 0 ] && printf '  %s: %s parts not finished, ≈ %s h %s min of one core\n' \
            "$protocol" "${proto_todo[$protocol]}" $((m / 60)) $((m % 60))
    done
    lanes=${LANES:-2}
    wall=$(((left + lanes - 1) / lanes))
    echo "$done_n parts finished, $todo_n not: ≈ $((left / 60)) h $((left % 60)) min of one core expected for them (≈ $((wall / 60)) h $((wall % 60)) min on $lanes lanes)"
    exit 0
fi
[ -x "$BENCH" ] || { echo "run-parts: $BENCH is not an executable (set BENCH)" >&2; exit 1; }

# `land` in place of the lane, once every part of one protocol is stored:
#   scripts/run-parts.sh <parts.txt> <work-dir> land <store-dir> <protocol.toml> <example-dir>
# merges that protocol's stored parts (`bench aggregate`, which draws the report), copies
# the merge into <example-dir> with scripts/example-report.sh, then removes those parts
# from <store-dir> and comments out their lines in parts.txt (rewritten whole, by rename).
# It refuses, changing nothing, while a part of the protocol is not stored.
if [ "$LANE" = land ]; then
    PROTO=${5:?usage: run-parts.sh <parts.txt> <work-dir> land <store-dir> <protocol.toml> <example-dir>}
    DEST=${6:?usage: run-parts.sh <parts.txt> <work-dir> land <store-dir> <protocol.toml> <example-dir>}
    [ -n "$STORE" ] || { echo "run-parts: land needs the store dir" >&2; exit 1; }
    paths=() missing=()
    while read -r protocol seeds methods name minutes rest; do
        [ "$protocol" = "$PROTO" ] || continue
        paths+=("$STORE/$name")
        finished "$STORE/$name" || missing+=("$name")
    done < <(part_lines)
    [ "${#paths[@]}" -gt 0 ] || { echo "run-parts: $PARTS names no part of $PROTO" >&2; exit 1; }
    if [ "${#missing[@]}" -gt 0 ]; then
        echo "run-parts: ${#missing[@]} of the ${#paths[@]} parts of $PROTO are not stored in $STORE: ${missing[*]}" >&2
        exit 1
    fi
    merged=$(mktemp -d "${TMPDIR:-/tmp}/land-XXXXXX")
    trap 'rm -rf "$merged"' EXIT
    "$BENCH" aggregate "${paths[@]}" --out "$merged/run"
    "$(dirname "$0")/example-report.sh" "$merged/run" "$DEST"
    rm -rf "${paths[@]}"
    awk -v p="$PROTO" '$0 !~ /^[[:space:]]*(#|$)/ && $1 == p { print "# " $0; next } { print }' "$PARTS" > "$PARTS.land-tmp"
    mv "$PARTS.land-tmp" "$PARTS"
    echo "landed ${#paths[@]} parts of $PROTO into $DEST; removed them from $STORE and commented out their lines in $PARTS"
    exit 0
fi

# store_part <run-dir> <dest>: what `bench aggregate` and the example report read of a
# finished part: run.toml and its CSVs (over 64 KiB gzip-compressed), of the per-query
# rows (queries.csv, pca.csv) and the similarity matrices (always compressed) seed 0's
# only (and of queries.csv every seed's last evaluation too), as
# scripts/example-report.sh keeps them; not its checkpoints, figures or report.
store_part() {
    local run=$1 dest=$2 tmp
    mkdir -p "$(dirname "$dest")"
    tmp=$(mktemp -d "$(dirname "$dest")/.part-XXXXXX")
    (cd "$run" && find . -type f -print0) |
        while IFS= read -r -d '' f; do
            case "$f" in
                ./run.toml) cp "$run/$f" "$tmp/$f"; continue ;;
                ./similarity/*__seed0__*.csv)
                    mkdir -p "$tmp/similarity"
                    gzip -n -9 -c "$run/$f" > "$tmp/$f.gz"
                    continue ;;
                ./queries.csv) awk -F, 'NR == FNR { k = $1 "," $2 "," $3; if (FNR > 1 && $4 + 0 > m[k]) m[k] = $4 + 0; next }
                    FNR == 1 || $3 == 0 || $4 + 0 == m[$1 "," $2 "," $3]' "$run/$f" "$run/$f" > "$tmp/$f" ;;
                ./pca.csv) awk -F, 'NR == 1 || $3 == 0' "$run/$f" > "$tmp/$f" ;;
                ./*/*) continue ;;
                ./*.csv) cp "$run/$f" "$tmp/$f" ;;
                *) continue ;;
            esac
            if [ "$(stat -c %s "$tmp/$f")" -gt $((64 * 1024)) ]; then gzip -n -9 "$tmp/$f"; fi
        done
    rm -rf "$dest"
    mv "$tmp" "$dest"
}

while true; do
    took=""
    while read -r protocol seeds methods name minutes rest; do
        if finished "$WORK/$name" || { [ -n "$STORE" ] && finished "$STORE/$name"; }; then
            if [ -n "$STORE" ] && finished "$WORK/$name" && ! finished "$STORE/$name"; then
                store_part "$WORK/$name" "$STORE/$name"
            fi
            continue
        fi
        if [ -n "$deadline" ] && [ -n "${minutes:-}" ] && [ ! -f "$WORK/$name/run.toml" ] &&
            [ $(($(date +%s) + minutes * 60)) -gt "$deadline" ]; then
            continue
        fi
        mkdir "$WORK/.lock-$name" 2>/dev/null || continue
        took=$name
        break
    done < <(part_lines)
    [ -z "$took" ] && { echo "$(date -u +%FT%TZ) lane $LANE: no part left"; exit 0; }
    resume=()
    [ -f "$WORK/$took/run.toml" ] && resume=(--resume)
    echo "$(date -u +%FT%TZ) lane $LANE: $took ($protocol seeds $seeds, $methods) ${resume[*]}"
    if "$BENCH" run "$protocol" --seeds "$seeds" --methods "$methods" --out "$WORK/$took" \
        --jobs 1 --quiet "${resume[@]}"; then
        echo "$(date -u +%FT%TZ) lane $LANE: $took finished"
        [ -n "$STORE" ] && store_part "$WORK/$took" "$STORE/$took"
    else
        echo "$(date -u +%FT%TZ) lane $LANE: $took failed (rc $?), see above" >&2
    fi
    rmdir "$WORK/.lock-$took"
done
