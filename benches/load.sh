#!/usr/bin/env bash
# Saturated REST throughput of fetching a finished job's summary, with 100 concurrent
# clients over loopback (wrk, 2 threads, 100 connections, DURATION s), and the idle memory
# of the server. The latency at the target rate (10,000 requests/s from 100 clients) is
# measured by `cargo bench --bench rest_load` instead: an open-loop generator on a core of
# its own (a closed-loop or Go generator sharing the cores with the server measured itself).
#
#   benches/load.sh [DURATION_SECONDS]
#
# Needs wrk (`apt-get install -y wrk`). Builds the release binary, starts
# `meshdeploy serve` on free loopback ports with a temporary SQLite database, measures the
# idle RSS (VmRSS of /proc/PID/status) after start-up, submits the paper example with
# `meshdeploy submit` (which waits until it is done), runs wrk against GET /v1/jobs/{id}, measures RSS again, and stops the
# server with SIGTERM.
set -euo pipefail
cd "$(dirname "$0")/.."
duration="${1:-10}"
command -v wrk > /dev/null || { echo "wrk is needed: apt-get install -y wrk" >&2; exit 2; }
cargo build --release --quiet
dir="$(mktemp -d)"
trap 'kill -TERM "$pid" 2> /dev/null || true; wait "$pid" 2> /dev/null || true; rm -rf "$dir"' EXIT
RUST_LOG=warn ./target/release/meshdeploy serve --http 127.0.0.1:0 --grpc 127.0.0.1:0 \
    --database "sqlite:$dir/load.db" > "$dir/out" 2> "$dir/err" &
pid=$!
for _ in $(seq 1 100); do grep -q listening "$dir/out" 2> /dev/null && break; sleep 0.1; done
http="$(sed -n 's/.*http=\([^ ]*\).*/\1/p' "$dir/out")"
sleep 1
echo "idle RSS after start: $(awk '/VmRSS/ {print $2, $3}' /proc/$pid/status)"
# Submit the example and wait until it is done, through the client of `meshdeploy submit`
# (one JSON line per job on stdout, with its id; exit 0 once it succeeded).
id="$(./target/release/meshdeploy submit --server "http://$http" --out "$dir" \
    examples/paper-18-bay.json 2> /dev/null | sed -n 's/.*"id":"\([^"]*\)".*/\1/p')"
[ -n "$id" ] || { echo "the example job did not succeed" >&2; exit 1; }
echo "summary document: $(curl -sf "http://$http/v1/jobs/$id" | wc -c) bytes"
echo "== wrk: saturated, 100 connections"
wrk -t2 -c100 -d"${duration}s" --latency "http://$http/v1/jobs/$id"
echo "(latency at the target rate: cargo bench --bench rest_load)"
echo "RSS after the load: $(awk '/VmRSS/ {print $2, $3}' /proc/$pid/status)"
