# Mono's C# compiler (mcs, C# 7.2) and NUnit 2.6 with its console runner: they compile and run the
# engine-free protocol assembly of the Unity package and its tests (tests/test_unity.py).
apt_install mono-mcs libnunit-cil-dev nunit-console
