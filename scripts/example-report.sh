#!/usr/bin/env bash
# Copies a finished run (or an aggregate) into a committed example report: report.md,
# run.toml, tables/, every PNG, the CSVs up to MAX_CSV_KB (default 512) and the SVGs up to
# MAX_SVG_KB (default 128). Bigger files (per-query rows, PCA coordinates, the memory
# activity of many cells, SVGs of dense maps) and the similarity matrices (`similarity/`,
# one CSV per cell, domain and stage) stay in the run directory: report.md's links to them
# are removed and a closing section lists them with their sizes, so the copy has no broken
# link. The copy is built in a temporary directory next to DEST and renamed over it.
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

mkdir -p "$(dirname "$DEST")"
TMP=$(mktemp -d "$(dirname "$DEST")/.example-XXXXXX")
trap 'rm -rf "$TMP"' EXIT
LEFT="$TMP/.left-out"
: > "$LEFT"

size_kb() { echo $(( ($(stat -c %s "$1") + 1023) / 1024 )); }
keep() { # keep <relative path>: copy it when small enough (PNGs and tables always), else list it
    local rel=$1 src="$RUN/$1"
    case "$rel" in
        *.png | tables/* | report.md | run.toml) ;;
        *.svg) if [ "$(size_kb "$src")" -gt "$MAX_SVG_KB" ]; then echo "$rel|$(size_kb "$src") KiB" >> "$LEFT"; return; fi ;;
        *) if [ "$(size_kb "$src")" -gt "$MAX_CSV_KB" ]; then echo "$rel|$(size_kb "$src") KiB" >> "$LEFT"; return; fi ;;
    esac
    mkdir -p "$TMP/$(dirname "$rel")"
    cp "$src" "$TMP/$rel"
}

if [ -d "$RUN/similarity" ]; then
    echo "similarity/|$(find "$RUN/similarity" -type f | wc -l) CSVs, $(du -sk "$RUN/similarity" | cut -f1) KiB" >> "$LEFT"
fi
(cd "$RUN" && find . -type f \( -name '*.csv' -o -name '*.png' -o -name '*.svg' -o -name '*.md' -o -name '*.tex' -o -name 'run.toml' \) \
    -not -path './.cells/*' -not -path './similarity/*' | sed 's|^\./||' | sort) | while read -r rel; do keep "$rel"; done

# Drop report.md's links to what was left out, then say what was.
if [ -s "$LEFT" ]; then
    while IFS='|' read -r rel _; do
        esc=$(printf '%s' "$rel" | sed 's/[.[\*^$/]/\\&/g')
        sed -i -e "s/ *(\[[A-Za-z]*\]($esc))//g" -e "s/, \[[A-Za-z]*\]($esc)//g" -e "s/\[[A-Za-z]*\]($esc), //g" "$TMP/report.md"
    done < "$LEFT"
    {
        echo
        echo "## Left out of this copy"
        echo
        echo "CSVs of the run larger than $MAX_CSV_KB KiB, SVGs larger than $MAX_SVG_KB KiB and the similarity matrices are not committed here (\`scripts/example-report.sh\`); rerun the protocol to get them:"
        echo
        sort "$LEFT" | while IFS='|' read -r rel what; do echo "- \`$rel\` ($what)"; done
    } >> "$TMP/report.md"
fi
N_LEFT=$(wc -l < "$LEFT")
rm -f "$LEFT"

rm -rf "$DEST.old"
[ -e "$DEST" ] && mv "$DEST" "$DEST.old"
mv "$TMP" "$DEST"
rm -rf "$DEST.old"
trap - EXIT
echo "example report: $DEST ($(find "$DEST" -type f | wc -l) files, $(du -sh "$DEST" | cut -f1)); left out: $N_LEFT entries (see the end of report.md)"
