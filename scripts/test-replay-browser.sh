#!/usr/bin/env bash
# The replay viewer checked in a real browser: installs Debian's chromium if missing
# (scripts/install-chromium.sh), then runs tests/replay_browser.rs with the browser required
# (the test fails instead of skipping when chromium is absent). See docs/REPLAY.md.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/install-chromium.sh
REPLAY_REQUIRE_BROWSER=1 cargo test --release --test replay_browser -- --nocapture "$@"
