#!/usr/bin/env bash
# The TensorBoard picture of docs/runs.md: the shipped farm DRQN's two training stages, exported
# from their run.h5 files, served by TensorBoard on localhost, photographed by headless Chromium.
#
#   bash docs/tensorboard_screenshot.sh [OUT.png]     (default docs/images/tensorboard.png)
#
# Needs the tensorboard extra and a Chromium (Debian: apt-get install chromium). PYTHON picks the
# interpreter of kartrl's environment (default: python3), TAGS the charts (a regex), SIZE the
# window (W,H).
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:-docs/images/tensorboard.png}
python=${PYTHON:-python3}
chromium=${CHROMIUM:-chromium}
tags=${TAGS:-'episode/(reward|finish_rate|race_time)|train/loss|speed/env|eval/finish_rate'}
logdir=$(mktemp -d)
profile=$(mktemp -d)
server=""
cleanup() {
    if [ -n "$server" ]; then kill "$server" 2>/dev/null || true; wait "$server" 2>/dev/null || true; fi
    rm -rf "$logdir" "$profile"
}
trap cleanup EXIT

"$python" -m kartrl runs export --tensorboard models/drqn-farm-stage1.run.h5 --out "$logdir/farm-stage1"
"$python" -m kartrl runs export --tensorboard models/drqn-farm-two-stage.run.h5 --out "$logdir/farm-stage2"

port=$("$python" -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')
"$python" -m tensorboard.main --logdir "$logdir" --host 127.0.0.1 --port "$port" >"$logdir/server.log" 2>&1 &
server=$!
for _ in $(seq 60); do
    if "$python" -c "import urllib.request; urllib.request.urlopen('http://127.0.0.1:$port/data/runs', timeout=1)" 2>/dev/null; then
        break
    fi
    sleep 1
done

"$chromium" --headless --no-sandbox --disable-gpu --no-first-run --disable-background-networking \
    --disable-component-update --disable-sync --user-data-dir="$profile" --hide-scrollbars \
    --window-size=${SIZE:-1000,1000} --virtual-time-budget=20000 --screenshot="$out" \
    "http://127.0.0.1:$port/#scalars&tagFilter=$tags&_smoothingWeight=0.8" 2>/dev/null
echo "wrote $out"
