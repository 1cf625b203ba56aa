#!/usr/bin/env bash
# Builds the Debian packages (cargo-deb), checks their contents and their
# systemd units (systemd-analyze verify), and starts both binaries taken
# from the extracted packages: the server, copied to another directory,
# must serve its embedded dashboard; the agent must link to it with its
# token from a file. Run by scripts/test.sh; needs cargo-deb on PATH (the
# test script installs it into target/tools), dpkg-deb and systemd-analyze.
set -euo pipefail
cd "$(dirname "$0")/.."

fail() { echo "packages: $*" >&2; exit 1; }

echo "-- cargo deb (release builds, the dashboard embedded)"
[ -f web/dist/index.html ] || bash scripts/web.sh
cargo deb -p aros-server --locked --quiet --dbgsym --compress-debug-symbols=zlib
cargo deb -p aros-agent --locked --quiet --dbgsym --compress-debug-symbols=zlib
server_deb=$(ls -t target/debian/aros-server_*.deb | head -1)
agent_deb=$(ls -t target/debian/aros-agent_*.deb | head -1)
echo "built $server_deb ($(du -h "$server_deb" | cut -f1)) and $agent_deb ($(du -h "$agent_deb" | cut -f1))"

work=$(mktemp -d)
trap 'kill $(jobs -p) 2>/dev/null || true; rm -rf "$work"' EXIT

echo "-- contents (dpkg-deb)"
for deb in "$server_deb" "$agent_deb"; do
  dpkg-deb --info "$deb" >/dev/null || fail "$deb: not a package"
done
# Listings captured first: `grep -q` on dpkg-deb's pipe would cut it short (SIGPIPE under pipefail).
server_files=$(dpkg-deb -c "$server_deb" | awk '{print $NF}')
agent_files=$(dpkg-deb -c "$agent_deb" | awk '{print $NF}')
for f in ./usr/bin/aros-server ./etc/aros/server.env ./usr/share/doc/aros-server/examples/nginx-aros.conf ./usr/share/doc/aros-server/copyright; do
  grep -qx "$f" <<<"$server_files" || fail "$server_deb lacks $f"
done
for f in ./usr/bin/aros-agent ./etc/aros/agent.toml ./usr/share/doc/aros-agent/copyright; do
  grep -qx "$f" <<<"$agent_files" || fail "$agent_deb lacks $f"
done
grep -q 'systemd/system/aros-server.service$' <<<"$server_files" || fail "$server_deb has no aros-server.service"
grep -q 'systemd/system/aros-agent.service$' <<<"$agent_files" || fail "$agent_deb has no aros-agent.service"
grep -q adduser <<<"$(dpkg-deb -f "$server_deb" Depends)" || fail "aros-server does not depend on adduser"
grep -q 'adduser --system' <<<"$(dpkg-deb -I "$server_deb" postinst)" || fail "aros-server's postinst creates no user"
grep -q 'adduser --system' <<<"$(dpkg-deb -I "$agent_deb" postinst)" || fail "aros-agent's postinst creates no user"
grep -qx /etc/aros/server.env <<<"$(dpkg-deb -I "$server_deb" conffiles)" || fail "server.env is not a conffile"
grep -qx /etc/aros/agent.toml <<<"$(dpkg-deb -I "$agent_deb" conffiles)" || fail "agent.toml is not a conffile"

echo "-- units (systemd-analyze verify, on the extracted packages)"
root="$work/root"
mkdir -p "$root"
dpkg-deb -x "$server_deb" "$root"
dpkg-deb -x "$agent_deb" "$root"
units=$(find "$root" -name 'aros-*.service')
for u in $units; do
  grep -q '^NoNewPrivileges=yes' "$u" && grep -q '^ProtectSystem=strict' "$u" && grep -q '^ProtectHome=yes' "$u" && grep -q '^PrivateTmp=yes' "$u" \
    && grep -q '^Restart=on-failure' "$u" && grep -q '^StateDirectory=' "$u" && grep -q '^User=aros' "$u" || fail "$u lacks its hardening, user, state directory or restart"
done
grep -q '^WatchdogSec=' $(find "$root" -name aros-agent.service) || fail "aros-agent.service has no watchdog"
grep -q '^LoadCredential=aros-robot-token:' $(find "$root" -name aros-agent.service) || fail "aros-agent.service loads no token credential"
# --root: ExecStart's binaries are looked up in the extracted tree, not on
# this machine. The tree stands for a Debian system with the packages
# installed: systemd's own targets and util-linux's kill (ExecReload) are
# copied in from this machine.
mkdir -p "$root/usr/lib/systemd/system" "$root/bin"
cp -n /usr/lib/systemd/system/*.target "$root/usr/lib/systemd/system/" 2>/dev/null || cp -n /lib/systemd/system/*.target "$root/usr/lib/systemd/system/"
cp /bin/kill "$root/bin/kill"
out=$(systemd-analyze verify --root="$root" $(for u in $units; do echo "${u#"$root"}"; done) 2>&1) || { echo "$out"; fail "systemd-analyze verify failed"; }
# verify prints warnings without failing on some of them: none allowed.
if echo "$out" | grep -v -e '^$' | grep -q .; then echo "$out"; fail "systemd-analyze verify warned"; fi
echo "both units verify"

echo "-- the installed binaries run"
elsewhere="$work/elsewhere"
mkdir -p "$elsewhere"
cp "$root/usr/bin/aros-server" "$root/usr/bin/aros-agent" "$elsewhere/"
port=$(python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1",0)); print(s.getsockname()[1])')
admin=aros_op_packages_test
(cd "$work" && AROS_ADMIN_TOKEN=$admin "$elsewhere/aros-server" --db "$work/aros.db" --listen "127.0.0.1:$port" >"$work/server.out" 2>"$work/server.log") &
for _ in $(seq 100); do curl -sf "http://127.0.0.1:$port/api/v1/health" >/dev/null && break; sleep 0.1; done
curl -sf "http://127.0.0.1:$port/api/v1/health" >/dev/null || { cat "$work/server.log"; fail "the packaged server did not answer"; }
page=$(curl -sf --compressed "http://127.0.0.1:$port/")
grep -q '<script type="module"' <<<"$page" || fail "/ is not the dashboard: ${page:0:200}"
headers=$(curl -sf -o /dev/null -D - -H 'Accept-Encoding: br, gzip' "http://127.0.0.1:$port/")
grep -qi '^content-encoding: br' <<<"$headers" || fail "/ not served brotli: $headers"
grep -qi '^cache-control: no-cache' <<<"$headers" || fail "/ is not no-cache: $headers"
etag=$(echo "$headers" | awk 'tolower($1)=="etag:" {print $2}' | tr -d '\r')
[ "$(curl -s -o /dev/null -w '%{http_code}' -H "If-None-Match: $etag" "http://127.0.0.1:$port/")" = 304 ] || fail "a matching ETag is not answered 304"
asset=$(grep -o -m1 '/assets/[^"]*\.js' <<<"$page" || true)
[ -n "$asset" ] || fail "no hashed asset named in index.html"
aheaders=$(curl -sf -o /dev/null -D - -H 'Accept-Encoding: gzip' "http://127.0.0.1:$port$asset")
grep -qi '^cache-control: public, max-age=31536000, immutable' <<<"$aheaders" || fail "$asset is not immutable: $aheaders"
grep -qi '^content-encoding: gzip' <<<"$aheaders" || fail "$asset not served gzip: $aheaders"
grep -qi '^content-type: text/javascript' <<<"$aheaders" || fail "$asset has the wrong type: $aheaders"
[ "$(curl -s -o /dev/null -w '%{http_code}' "http://127.0.0.1:$port/no-such-page")" = 404 ] || fail "a missing page is not 404"
echo "the packaged server, copied to $elsewhere, serves its embedded dashboard"

token=$(curl -sf -H "Authorization: Bearer $admin" -H 'Content-Type: application/json' -d '{"name":"packaged"}' "http://127.0.0.1:$port/api/v1/robots" | python3 -c 'import json,sys; print(json.load(sys.stdin)["token"])')
# The token as the systemd credential `aros-robot-token` would present it.
printf '%s\n' "$token" >"$work/aros-robot-token"
chmod 600 "$work/aros-robot-token"
"$elsewhere/aros-agent" --version | grep -q aros-agent || fail "aros-agent --version"
cat >"$work/agent.toml" <<TOML
server = "http://127.0.0.1:$port"
name = "packaged"
time-scale = 10
TOML
CREDENTIALS_DIRECTORY="$work" "$elsewhere/aros-agent" run --config "$work/agent.toml" --spool "$work/spool" 2>"$work/agent.log" &
for _ in $(seq 100); do
  grep -q '"link":"online"' <<<"$(curl -sf -H "Authorization: Bearer $admin" "http://127.0.0.1:$port/api/v1/robots")" && break
  sleep 0.2
done
grep -q '"link":"online"' <<<"$(curl -sf -H "Authorization: Bearer $admin" "http://127.0.0.1:$port/api/v1/robots")" || { cat "$work/agent.log"; fail "the packaged agent did not come online"; }
echo "the packaged agent, with its config file and its token as a systemd credential, is online"
echo "packages: ok"
