# The report page in a browser: report.html rendered by headless Chromium (Debian's `chromium`
# package) to a full-page PNG, report.png, by pipelines/render.sh (which writes it atomically
# and says how to install chromium when it is missing). Not part of `make calibrate`, which
# needs only cargo; `make render` asks for it.

## CHROMIUM: the browser `make render` uses.
CHROMIUM ?= /usr/bin/chromium
## RENDER_WIDTH: the browser window width of `make render`, CSS px (the height follows the page).
RENDER_WIDTH ?= 1280

$(O)/report.png: $(O)/report.html pipelines/render.sh $(O)/report.png.flags
	CHROMIUM=$(CHROMIUM) RENDER_WIDTH=$(RENDER_WIDTH) bash pipelines/render.sh $< $@
