# iproute2's ip (netns, tuntap) for tests/test_netns.py, which makes its own hosts and impaired links.
apt_install iproute2
