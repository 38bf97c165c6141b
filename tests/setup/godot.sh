# Godot 4 for tests/test_godot.py. Debian 12 ships only Godot 3, so Godot 4 is installed from Debian
# testing (forky) into a root of its own with mmdebstrap, and run through that root's dynamic loader.
# The root is cached; set WAMT_GODOT_ROOT to keep it elsewhere.
WAMT_GODOT_ROOT="${WAMT_GODOT_ROOT:-$HOME/.cache/wamt/godot-forky}"
export WAMT_GODOT_ROOT

install_godot_root() {
    [ -x "$WAMT_GODOT_ROOT/usr/bin/godot" ] && return 0
    if [ "$(id -u)" != 0 ]; then
        echo "tests/setup/godot.sh: building the Godot 4 root needs root: Godot tests skip" >&2
        return 0
    fi
    apt_install mmdebstrap
    # The host's own mirror, so that no mirror is written into the repository.
    local mirror
    mirror="$(awk '/^URIs:/ {print $2; exit}' /etc/apt/sources.list.d/debian.sources)"
    rm -rf "$WAMT_GODOT_ROOT.partial"
    mkdir -p "$(dirname "$WAMT_GODOT_ROOT")"
    # The mirror's snapshot of forky has expired: without Check-Valid-Until apt rejects it.
    mmdebstrap --quiet --variant=apt --aptopt='Acquire::Check-Valid-Until "false"' \
        --include=godot \
        --dpkgopt='path-exclude=/usr/share/doc/*' --dpkgopt='path-exclude=/usr/share/man/*' \
        --dpkgopt='path-exclude=/usr/share/locale/*' \
        forky "$WAMT_GODOT_ROOT.partial" "$mirror"
    mv "$WAMT_GODOT_ROOT.partial" "$WAMT_GODOT_ROOT"
}

install_godot_root
