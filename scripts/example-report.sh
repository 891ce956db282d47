#!/usr/bin/env bash
# Copies a finished run (or an aggregate) into a committed example report that `bench
# report` can redraw: report.md, run.toml, tables/, every PNG, every CSV the report reads
# and the SVGs up to MAX_SVG_KB (default 128).
# - CSVs over MAX_CSV_KB (default 512) are stored gzip-compressed as <name>.csv.gz (the
#   report and `bench results` read either);
# - the per-query rows (queries.csv), the PCA coordinates (pca.csv) and the similarity
#   matrices (similarity/, always compressed) are kept for the protocol's first seed only:
#   the report draws its qualitative views from that seed alone;
# - larger SVGs are left out (`bench report` on the copy draws them again): report.md's
#   links to them are removed.
# A closing section of report.md says what was compressed, pruned and left out. The copy
# is built in a temporary directory next to DEST and renamed over it. RUN may itself be
# such a copy (its .csv.gz files are read; its closing section is replaced): to redraw a
# committed example with the current build, `bench report` a copy of it, then copy back.
#
#   cp -r reports/examples/campus /tmp/c && bench report /tmp/c && scripts/example-report.sh /tmp/c reports/examples/campus
#
#   scripts/example-report.sh reports/city-<time> reports/examples/city
#   MAX_CSV_KB=1024 scripts/example-report.sh reports/campus-all reports/examples/campus
set -euo pipefail

RUN=${1:?usage: example-report.sh <run-dir> <dest-dir>}
DEST=${2:?usage: example-report.sh <run-dir> <dest-dir>}
MAX_CSV_KB=${MAX_CSV_KB:-512}
MAX_SVG_KB=${MAX_SVG_KB:-128}
[ -f "$RUN/report.md" ] || { echo "example-report: $RUN/report.md not found (run \`bench report $RUN\` first)" >&2; exit 1; }
[ -f "$RUN/run.toml" ] || { echo "example-report: $RUN/run.toml not found: not a run directory" >&2; exit 1; }
[ -f "$RUN/curves.csv" ] || [ -f "$RUN/curves.csv.gz" ] || { echo "example-report: $RUN/curves.csv not found: not a finished run" >&2; exit 1; }

mkdir -p "$(dirname "$DEST")"
TMP=$(mktemp -d "$(dirname "$DEST")/.example-XXXXXX")
trap 'rm -rf "$TMP"' EXIT
LEFT="$TMP/.left-out"
PACKED="$TMP/.packed"
: > "$LEFT"
: > "$PACKED"

# The first seed: that of the first data row of curves.csv (rows are in protocol order).
# (A committed example holds some CSVs as .csv.gz: they are read, and stored again, alike.)
SEED=$(for f in "$RUN/curves.csv" "$RUN/curves.csv.gz"; do [ -f "$f" ] && { zcat -f "$f" | awk -F, 'NR == 2 { print $3; exit }'; break; }; done)

size_kb() { echo $(( ($(stat -c %s "$1") + 1023) / 1024 )); }
# store <file in TMP>: compress it in place when larger than MAX_CSV_KB.
store() {
    local f=$1
    if [ "$(size_kb "$f")" -gt "$MAX_CSV_KB" ]; then
        echo "${f#"$TMP"/}|$(size_kb "$f") KiB" >> "$PACKED"
        gzip -n -9 "$f"
    fi
}
keep() { # keep <relative path>
    local rel=$1 src="$RUN/$1"
    case "$rel" in # a compressed CSV: its content, under the plain name
        *.csv.gz) [ -f "$RUN/${rel%.gz}" ] && return; rel=${rel%.gz}; src=$(mktemp); zcat "$RUN/$1" > "$src" ;;
    esac
    case "$rel" in
        *.svg) if [ "$(size_kb "$src")" -gt "$MAX_SVG_KB" ]; then echo "$rel|$(size_kb "$src") KiB" >> "$LEFT"; return; fi ;;
    esac
    mkdir -p "$TMP/$(dirname "$rel")"
    case "$rel" in
        queries.csv)
            # Seed $SEED's rows, and every seed's rows of its cell's last evaluation (the
            # precision-recall figure and AUC-PR table average those over the seeds).
            awk -F, -v s="$SEED" 'NR == FNR { k = $1 "," $2 "," $3; if (FNR > 1 && $4 + 0 > m[k]) m[k] = $4 + 0; next }
                FNR == 1 || $3 == s || $4 + 0 == m[$1 "," $2 "," $3]' "$src" "$src" > "$TMP/$rel"
            store "$TMP/$rel" ;;
        pca.csv)
            awk -F, -v s="$SEED" 'NR == 1 || $3 == s' "$src" > "$TMP/$rel"
            store "$TMP/$rel" ;;
        *.csv) cp "$src" "$TMP/$rel"; store "$TMP/$rel" ;;
        *) cp "$src" "$TMP/$rel" ;;
    esac
    case "$1" in *.csv.gz) rm -f "$src" ;; esac
}

(cd "$RUN" && find . -type f \( -name '*.csv' -o -name '*.csv.gz' -o -name '*.png' -o -name '*.svg' -o -name '*.md' -o -name '*.tex' -o -name 'run.toml' \) \
    -not -path './.cells/*' -not -path './similarity/*' | sed 's|^\./||' | sort) | while read -r rel; do keep "$rel"; done
N_SIM=0
if [ -d "$RUN/similarity" ]; then
    mkdir -p "$TMP/similarity"
    for f in "$RUN"/similarity/*__seed"$SEED"__*.csv "$RUN"/similarity/*__seed"$SEED"__*.csv.gz; do
        [ -e "$f" ] || continue
        case "$f" in
            *.gz) [ -e "${f%.gz}" ] && continue; cp "$f" "$TMP/similarity/$(basename "$f")" ;;
            *) gzip -n -9 -c "$f" > "$TMP/similarity/$(basename "$f").gz" ;;
        esac
        N_SIM=$((N_SIM + 1))
    done
fi

# A report.md copied from an earlier copy ends with that copy's account: drop it.
if grep -q '^## How this copy was made$' "$TMP/report.md"; then
    sed -i -e '/^## How this copy was made$/,$d' "$TMP/report.md"
    sed -i -e '$d' "$TMP/report.md" # the blank line written before it
fi
# Drop report.md's links to what was left out, then say what was done.
while IFS='|' read -r rel _; do
    esc=$(printf '%s' "$rel" | sed 's/[.[\*^$/]/\\&/g')
    sed -i -e "s/ *(\[[A-Za-z]*\]($esc))//g" -e "s/, \[[A-Za-z]*\]($esc)//g" -e "s/\[[A-Za-z]*\]($esc), //g" "$TMP/report.md"
done < "$LEFT"
{
    echo
    echo "## How this copy was made"
    echo
    echo "\`scripts/example-report.sh\` copied the run; \`bench report\` on this folder draws every figure and table again."
    echo "The per-query rows (\`queries.csv\`: every seed's last evaluation, for the precision-recall figure, and seed $SEED's whole stream), the PCA coordinates (\`pca.csv\`) and the similarity matrices ($N_SIM files in \`similarity/\`, compressed) are kept for seed $SEED only, the seed the qualitative views are drawn from."
    if [ -s "$PACKED" ]; then
        echo "Stored compressed (\`.gz\`, read as they are):"
        echo
        sort "$PACKED" | while IFS='|' read -r rel what; do echo "- \`$rel\` ($what)"; done
    fi
    if [ -s "$LEFT" ]; then
        echo
        echo "Left out (SVGs larger than $MAX_SVG_KB KiB; \`bench report\` draws them again):"
        echo
        sort "$LEFT" | while IFS='|' read -r rel what; do echo "- \`$rel\` ($what)"; done
    fi
} >> "$TMP/report.md"
N_LEFT=$(wc -l < "$LEFT")
N_PACKED=$(wc -l < "$PACKED")
rm -f "$LEFT" "$PACKED"

rm -rf "$DEST.old"
[ -e "$DEST" ] && mv "$DEST" "$DEST.old"
mv "$TMP" "$DEST"
rm -rf "$DEST.old"
trap - EXIT
echo "example report: $DEST ($(find "$DEST" -type f | wc -l) files, $(du -sh "$DEST" | cut -f1)); compressed: $N_PACKED CSVs; left out: $N_LEFT SVGs (see the end of report.md)"
