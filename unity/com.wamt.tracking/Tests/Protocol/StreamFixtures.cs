using System;
using System.Collections.Generic;
using System.Globalization;
using System.IO;
using NUnit.Framework;

namespace Wamt.Protocol.Tests
{
    /// <summary>
    /// Packets produced by the real Python adapters, written by tests/test_unity.py into the folder
    /// named by WAMT_FIXTURES: *.packets (each datagram behind its big-endian int32 length) and
    /// expected.txt (one line per sequence, id and joint, Unity axes, nan when untracked).
    /// </summary>
    public static class StreamFixtures
    {
        public static string Folder()
        {
            var folder = Environment.GetEnvironmentVariable("WAMT_FIXTURES");
            if (string.IsNullOrEmpty(folder))
            {
                Assert.Ignore("WAMT_FIXTURES is not set: tests/test_unity.py generates the packets");
            }
            return folder;
        }

        public static List<byte[]> Packets(string name)
        {
            var data = File.ReadAllBytes(Path.Combine(Folder(), name));
            var packets = new List<byte[]>();
            for (var at = 0; at + 4 <= data.Length;)
            {
                var length = (data[at] << 24) | (data[at + 1] << 16) | (data[at + 2] << 8) | data[at + 3];
                var packet = new byte[length];
                Array.Copy(data, at + 4, packet, 0, length);
                packets.Add(packet);
                at += 4 + length;
            }
            return packets;
        }

        /// <summary>(sequence, id, joint) -> pc, rc, x, y, z, qx, qy, qz, qw.</summary>
        public static Dictionary<string, double[]> Expected()
        {
            var expected = new Dictionary<string, double[]>();
            foreach (var line in File.ReadAllLines(Path.Combine(Folder(), "expected.txt")))
            {
                var f = line.Split(' ');
                var values = new double[9];
                for (var i = 0; i < 9; i++)
                {
                    values[i] = double.Parse(f[3 + i], CultureInfo.InvariantCulture);
                }
                expected[f[0] + " " + f[1] + " " + f[2]] = values;
            }
            return expected;
        }

        public static string Key(long sequence, long id, int joint)
        {
            return sequence + " " + id + " " + joint;
        }
    }
}
