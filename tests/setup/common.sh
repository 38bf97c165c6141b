# Sourced by tests/run and the other tests/setup scripts: install Debian packages when missing.
apt_install() {
    local missing=()
    for pkg in "$@"; do
        dpkg-query -W -f='${Status}' "$pkg" 2>/dev/null | grep -q "install ok installed" || missing+=("$pkg")
    done
    [ ${#missing[@]} -eq 0 ] && return 0
    local sudo=""
    if [ "$(id -u)" != 0 ]; then
        if command -v sudo >/dev/null 2>&1; then sudo=sudo; else
            echo "tests/setup: cannot install ${missing[*]} (no root, no sudo): tests needing them skip" >&2
            return 0
        fi
    fi
    if [ -z "${WAMT_APT_UPDATED:-}" ]; then
        $sudo apt-get update -qq
        export WAMT_APT_UPDATED=1
    fi
    DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
}
