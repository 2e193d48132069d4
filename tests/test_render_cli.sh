#!/bin/bash
# ibpt-render's command line (issue 12, items 5 and 6): the output follows
# its extension (.exr an EXR, .png a PNG, anything else an error before any
# device is opened); an output folder that is missing or takes no file
# fails before rendering; a scene without light gets a warning; the
# progress bar never reads 100% while a pass is unfinished.
# Usage: test_render_cli.sh IBPT_RENDER SOURCE_DIR
set -u
render=$1
src=$2
dir=$(mktemp -d /tmp/ibpt-test-render-cli-XXXXXX)
trap 'rm -rf "$dir"' EXIT
fails=0
fail() { echo "FAIL: $*" >&2; fails=$((fails + 1)); }
scene=$src/scenes/cornell-caustic.json
small=(--width 16 --height 16 --spp 4)

# expect RC PATTERN CMD...: the exit status and a pattern in stderr; no
# device opened (nothing rendered) when RC is not 0.
expect() {
  local rc=$1 pat=$2
  shift 2
  "$@" >"$dir/out" 2>"$dir/err"
  local got=$?
  [ "$got" = "$rc" ] || fail "$*: exit $got, not $rc: $(cat "$dir/err")"
  grep -q -- "$pat" "$dir/err" || fail "$*: stderr lacks \"$pat\": $(cat "$dir/err")"
  if [ "$rc" != 0 ] && grep -q '^device ' "$dir/err"; then fail "$*: a device was opened before the refusal"; fi
}

expect 2 'must end in .exr' "$render" "$scene" --out "$dir/x.jpg" "${small[@]}"
expect 2 'must end in .exr' "$render" "$scene" --out "$dir/x" "${small[@]}"
expect 2 'preview must end in .png' "$render" "$scene" --out "$dir/x.exr" --png "$dir/p.exr" "${small[@]}"
expect 1 'does not exist' "$render" "$scene" --out "$dir/no/such/x.exr" "${small[@]}"
expect 1 'cannot write' "$render" "$scene" --out /proc/x.exr "${small[@]}"
expect 1 'does not exist' "$render" "$scene" --out "$dir/x.exr" --png "$dir/none/p.png" "${small[@]}"
mkdir "$dir/adir.exr"
expect 1 'is a folder' "$render" "$scene" --out "$dir/adir.exr" "${small[@]}"
expect 2 'is missing' "$render" "$scene"
expect 2 '--width and --height go together' "$render" "$scene" --out "$dir/x.exr" --width 16 --spp 4
expect 2 '--width and --height go together' "$render" "$scene" --out "$dir/x.exr" --height 16 --spp 4
expect 2 '--exposure applies to PNG output only' "$render" "$scene" --out "$dir/x.exr" --exposure 1 "${small[@]}"
[ -e "$dir/x.jpg" ] || [ -e "$dir/x" ] && fail "a refused output was written"
ls -A "$dir" | grep -q '^\.ibpt-probe' && fail "a probe file was left behind"

# By extension: a PNG and an EXR.
expect 0 "device " "$render" "$scene" --out "$dir/a.png" "${small[@]}"
head -c 8 "$dir/a.png" | od -An -tx1 | grep -q '89 50 4e 47 0d 0a 1a 0a' || fail "--out a.png is not a PNG"
expect 0 "device " "$render" "$scene" --out "$dir/a.EXR" "${small[@]}"
head -c 4 "$dir/a.EXR" | od -An -tx1 | grep -q '76 2f 31 01' || fail "--out a.EXR is not an OpenEXR file"

# No light: a warning, and the render still runs.
cat >"$dir/dark.json" <<'EOF'
{"format": "ibpt-scene/1", "film": {"width": 8, "height": 8}, "camera": {"type": "pinhole",
 "origin": [0,0,3], "target": [0,0,0], "up": [0,1,0], "fov_y": 40},
 "materials": {"w": {"type": "diffuse", "reflectance": [0.5,0.5,0.5]}},
 "shapes": [{"type": "sphere", "center": [0,0,0], "radius": 1, "material": "w"}]}
EOF
expect 0 'warning: .*no light' "$render" "$dir/dark.json" --out "$dir/dark.exr" --spp 2
"$render" "$scene" --out "$dir/lit.exr" "${small[@]}" --quiet 2>"$dir/err" >/dev/null
grep -q 'no light' "$dir/err" && fail "a lit scene got the no-light warning"

# The bar on a terminal (script gives a pty): every update of a render of
# 512 + 512 passes in chunks of 256 (2^18 paths: a smaller render is not
# cut finer), alternating PT and LT, so PT reaches 512 while LT is at
# 256. No 100% before both are at 512.
if command -v script >/dev/null; then
  script -qec "$render $scene --out $dir/bar.exr --width 32 --height 32 --spp 512 --ratio 1:1" /dev/null \
    >"$dir/tty" 2>&1 </dev/null || fail "the render on a pty failed: $(tail -c 300 "$dir/tty")"
  tr '\r' '\n' <"$dir/tty" | grep -E '^\[[#-]+\] +[0-9]+%' >"$dir/bars"
  [ "$(wc -l <"$dir/bars")" -ge 4 ] || fail "too few progress updates: $(cat "$dir/bars")"
  while read -r line; do
    pc=$(sed -E 's/^\[[#-]+\] +([0-9]+)%.*/\1/' <<<"$line")
    pt=$(sed -E 's/.* pt ([0-9]+) .*/\1/' <<<"$line")
    lt=$(sed -E 's/.* lt ([0-9]+) spp.*/\1/' <<<"$line")
    if [ "$pc" -ge 100 ] && { [ "$pt" -lt 512 ] || [ "$lt" -lt 512 ]; }; then
      fail "the bar reads $pc% with pt $pt lt $lt of 512: $line"
    fi
  done <"$dir/bars"
  tail -n 1 "$dir/bars" | grep -q ' 100%  pt 512  lt 512 spp' || fail "the last update is not 100%: $(tail -n 1 "$dir/bars")"
else
  echo "script(1) missing: the terminal bar is not checked"
fi

if [ "$fails" -ne 0 ]; then
  echo "test_render_cli: $fails failure(s)"
  exit 1
fi
echo "test_render_cli: outputs by extension, refusals before rendering, the no-light warning, no 100% with a pass unfinished: all passed"
