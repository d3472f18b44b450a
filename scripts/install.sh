#!/usr/bin/env bash
# Installs hazardd where its systemd unit expects it:
#   PREFIX/bin/hazardd, PREFIX/bin/hazardctl      (PREFIX default /usr)
#   /etc/hazardd/hazardd.toml                    (kept if it exists)
#   /etc/systemd/system/hazardd.service
#   /usr/share/doc/hazardd/ (README and docs/, the unit's Documentation=)
# and, on a real install (no DESTDIR), the hazardd system user in the
# dialout and video groups, then `systemctl daemon-reload`.
#
#   sudo scripts/install.sh              # build (release) and install
#   DESTDIR=/tmp/stage scripts/install.sh   # stage only, no user, no root
#   BIN_DIR=target/release SKIP_BUILD=1 …   # install binaries built before
set -euo pipefail
cd "$(dirname "$0")/.."
prefix=${PREFIX:-/usr}
dest=${DESTDIR:-}
bin_dir=${BIN_DIR:-target/release}
if [ "${SKIP_BUILD:-0}" != 1 ]; then
  cargo build --release --locked --bins
fi
for b in hazardd hazardctl; do
  [ -x "$bin_dir/$b" ] || { echo "install.sh: no $bin_dir/$b (build first)" >&2; exit 1; }
done
install -Dm755 "$bin_dir/hazardd" "$dest$prefix/bin/hazardd"
install -Dm755 "$bin_dir/hazardctl" "$dest$prefix/bin/hazardctl"
# The unit runs /usr/bin/hazardd; another prefix gets a unit that says so.
mkdir -p "$dest/etc/systemd/system"
sed "s#/usr/bin/hazardd#$prefix/bin/hazardd#g" systemd/hazardd.service \
  > "$dest/etc/systemd/system/hazardd.service"
chmod 644 "$dest/etc/systemd/system/hazardd.service"
if [ -e "$dest/etc/hazardd/hazardd.toml" ]; then
  echo "install.sh: keeping $dest/etc/hazardd/hazardd.toml"
else
  install -Dm644 config/hazardd.toml "$dest/etc/hazardd/hazardd.toml"
fi
install -Dm644 README.md "$dest/usr/share/doc/hazardd/README.md"
for d in docs/*.md; do
  install -Dm644 "$d" "$dest/usr/share/doc/hazardd/$d"
done
if [ -z "$dest" ]; then
  id hazardd >/dev/null 2>&1 ||
    useradd --system --no-create-home --shell /usr/sbin/nologin hazardd
  usermod -aG dialout,video hazardd
  systemctl daemon-reload 2>/dev/null || true
  echo "installed; start it with: systemctl enable --now hazardd"
else
  echo "staged in $dest"
fi
