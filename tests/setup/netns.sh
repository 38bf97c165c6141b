# iproute2's ip (netns, veth) and tc (netem) for tests/test_netns.py, which makes its own hosts.
apt_install iproute2
