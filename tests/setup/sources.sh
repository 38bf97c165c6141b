# OpenNI 2 for tests/test_source_openni.py: the -dev package provides the unversioned libOpenNI2.so that
# the openni Python bindings load, and OpenNI 2's Dummy test device driver. pyserial and openni come
# with the test extra (pyproject.toml).
apt_install libopenni2-dev
