#!/usr/bin/env bash
# render.sh HTML PNG: a full-page screenshot of a self-contained page in headless Chromium
# (Debian's `chromium` package). Two runs: the first loads a copy of the page with a one-line
# script at its end that writes the laid-out page height into the DOM (`--dump-dom`), the second
# screenshots the page itself in a window of RENDER_WIDTH x that height, so the PNG holds the
# whole page whatever its length. The PNG goes to a temporary name beside PNG and is renamed
# into place only once it is complete. CHROMIUM overrides the browser (default
# /usr/bin/chromium); RENDER_WIDTH the window width in CSS px (default 1280).
set -euo pipefail

if [ $# -ne 2 ]; then
  echo "usage: $0 HTML PNG" >&2
  exit 2
fi
html=$1
png=$2
chromium=${CHROMIUM:-/usr/bin/chromium}
width=${RENDER_WIDTH:-1280}
# The tallest window Chromium's software compositor is asked for; a longer page is cut there.
max_height=30000

if [ ! -x "$chromium" ]; then
  echo "render: $chromium not found: install Debian's chromium package (apt-get install chromium)" >&2
  exit 127
fi
if [ ! -f "$html" ]; then
  echo "render: $html: no such file" >&2
  exit 2
fi

abs_html="$(cd "$(dirname "$html")" && pwd)/$(basename "$html")"
out_dir="$(cd "$(dirname "$png")" && pwd)"
tmp=$(mktemp -d "$out_dir/.render.XXXXXX")
trap 'rm -rf "$tmp"' EXIT

# A private profile per run: no state from (or to) the user's, and concurrent runs do not find
# each other's browser and hand the job to it.
flags=(--headless --no-sandbox --disable-gpu --disable-background-networking --disable-extensions
  --disable-component-update --disable-sync --no-first-run --no-default-browser-check
  --hide-scrollbars --user-data-dir="$tmp/profile")

# 1. The page height at this width.
marker='<script>document.body.setAttribute("data-render-height",String(document.documentElement.scrollHeight))</script>'
sed "s#</body>#$marker</body>#" "$abs_html" > "$tmp/measure.html"
"$chromium" "${flags[@]}" --window-size="$width,100" --dump-dom "file://$tmp/measure.html" \
  > "$tmp/measure.dom" 2> "$tmp/measure.log" || {
  echo "render: chromium failed measuring $html:" >&2
  cat "$tmp/measure.log" >&2
  exit 1
}
height=$(sed -n 's/.*data-render-height="\([0-9]*\)".*/\1/p' "$tmp/measure.dom" | head -n 1)
if [ -z "$height" ] || [ "$height" -le 0 ]; then
  echo "render: could not measure the height of $html (no <body>, or the page did not load)" >&2
  exit 1
fi
if [ "$height" -gt "$max_height" ]; then
  echo "render: $html is ${height} px tall; the PNG shows its first ${max_height} px" >&2
  height=$max_height
fi

# 2. The screenshot, of the page itself.
"$chromium" "${flags[@]}" --window-size="$width,$height" --screenshot="$tmp/page.png" \
  "file://$abs_html" > "$tmp/shot.log" 2>&1 || {
  echo "render: chromium failed rendering $html:" >&2
  cat "$tmp/shot.log" >&2
  exit 1
}
if [ "$(head -c 8 "$tmp/page.png" 2>/dev/null | od -An -tx1 | tr -d ' \n')" != "89504e470d0a1a0a" ]; then
  echo "render: chromium wrote no PNG for $html:" >&2
  cat "$tmp/shot.log" >&2
  exit 1
fi
mv -f "$tmp/page.png" "$png"
echo "render: $png (${width}x${height})"
