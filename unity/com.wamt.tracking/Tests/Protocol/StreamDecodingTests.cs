using System;
using System.Collections.Generic;
using NUnit.Framework;

namespace Wamt.Protocol.Tests
{
    public class StreamDecodingTests
    {
        private static List<TrackingFrame> Decode(string file, Func<byte[], TrackingFrame> push)
        {
            var frames = new List<TrackingFrame>();
            foreach (var packet in StreamFixtures.Packets(file))
            {
                var frame = push(packet);
                if (frame != null)
                {
                    frames.Add(frame);
                }
            }
            return frames;
        }

        private static List<TrackingFrame> DecodeJson(string file)
        {
            var assembler = new JsonFrameAssembler();
            var frames = Decode(file, p => assembler.Push(p, p.Length));
            Assert.AreEqual(0, assembler.Rejected);
            return frames;
        }

        private static List<TrackingFrame> DecodeOsc(string file)
        {
            var assembler = new OscFrameAssembler();
            var frames = Decode(file, p => assembler.Push(p, p.Length));
            Assert.AreEqual(0, assembler.Rejected);
            return frames;
        }

        private static void AssertMatchesExpected(List<TrackingFrame> frames, double tolerance)
        {
            var expected = StreamFixtures.Expected();
            var compared = 0;
            foreach (var frame in frames)
            {
                Assert.AreEqual(frame.Users, frame.People.Count);
                foreach (var pose in frame.People.Values)
                {
                    for (var j = 0; j < Joints.Count; j++)
                    {
                        var want = expected[StreamFixtures.Key(frame.Sequence, pose.Id, j)];
                        Assert.AreEqual(want[0] > 0, pose.PositionConfidence[j] > 0, "position tracked, joint " + j);
                        Assert.AreEqual(want[1] > 0, pose.RotationConfidence[j] > 0, "rotation tracked, joint " + j);
                        var p = Handedness.ToUnity(pose.Positions[j]);
                        var q = Handedness.ToUnity(pose.Rotations[j]);
                        if (want[0] > 0)
                        {
                            Assert.AreEqual(want[2], p.X, tolerance);
                            Assert.AreEqual(want[3], p.Y, tolerance);
                            Assert.AreEqual(want[4], p.Z, tolerance);
                        }
                        if (want[1] > 0)
                        {
                            var dot = Math.Abs(want[5] * q.X + want[6] * q.Y + want[7] * q.Z + want[8] * q.W);
                            Assert.AreEqual(1.0, dot, tolerance, "rotation of joint " + j);
                        }
                        compared++;
                    }
                }
            }
            Assert.Greater(compared, 0);
        }

        [Test]
        public void JsonPartsAndJointRangesReassembleIntoTheFramesThatWereSent()
        {
            var frames = DecodeJson("frames.json.packets");
            Assert.AreEqual(StreamFixtures.Packets("frames.json.packets").Count > frames.Count, true);
            AssertMatchesExpected(frames, 1e-3);
        }

        [Test]
        public void OscBundlesSplitByUserReassembleIntoTheFramesThatWereSent()
        {
            var frames = DecodeOsc("frames.osc.packets");
            Assert.Less(frames.Count, StreamFixtures.Packets("frames.osc.packets").Count);
            AssertMatchesExpected(frames, 1e-4);
        }

        [Test]
        public void LiveServeStreamsDecodeToTheSamePosesInBothFormats()
        {
            var json = DecodeJson("serve.json.packets");
            var osc = new Dictionary<long, TrackingFrame>();
            foreach (var frame in DecodeOsc("serve.osc.packets"))
            {
                osc[frame.Sequence] = frame;
            }
            var compared = 0;
            foreach (var frame in json)
            {
                TrackingFrame other;
                if (!osc.TryGetValue(frame.Sequence, out other))
                {
                    continue;
                }
                foreach (var pose in frame.People.Values)
                {
                    var twin = other.People[pose.Id];
                    for (var j = 0; j < Joints.Count; j++)
                    {
                        if (pose.PositionConfidence[j] > 0)
                        {
                            Assert.AreEqual(pose.Positions[j].X, twin.Positions[j].X, 1e-3);
                            Assert.AreEqual(pose.Positions[j].Z, twin.Positions[j].Z, 1e-3);
                            compared++;
                        }
                    }
                }
            }
            Assert.Greater(compared, 24 * 10, "the live streams shared too few frames");
        }

        [Test]
        public void HandednessMirrorsZ()
        {
            var p = Handedness.ToUnity(new Vec3(1f, 2f, 3f));
            var q = Handedness.ToUnity(new Quat(0.1f, 0.2f, 0.3f, 0.927f));
            Assert.AreEqual(new[] { 1f, 2f, -3f }, new[] { p.X, p.Y, p.Z });
            Assert.AreEqual(new[] { -0.1f, -0.2f, 0.3f, 0.927f }, new[] { q.X, q.Y, q.Z, q.W });
        }

        [Test]
        public void JsonReaderRejectsNaNAndTrailingText()
        {
            Assert.Throws<FormatException>(() => JsonReader.Parse("[NaN]"));
            Assert.Throws<FormatException>(() => JsonReader.Parse("{\"a\":1} x"));
            Assert.AreEqual(null, ((List<object>)JsonReader.Parse("[null]"))[0]);
        }
    }
}
