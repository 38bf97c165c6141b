# iproute2's ip (netns, tuntap) for tests/test_netns.py, which makes its own hosts and impaired links.
apt_install iproute2
# The impaired links are TUN devices: some containers lack the device node though the kernel has TUN.
if [ ! -e /dev/net/tun ] && [ "$(id -u)" = 0 ]; then
    mkdir -p /dev/net && mknod /dev/net/tun c 10 200 && chmod 600 /dev/net/tun \
        || echo "tests/setup: cannot make /dev/net/tun: the namespace test cannot run" >&2
fi
