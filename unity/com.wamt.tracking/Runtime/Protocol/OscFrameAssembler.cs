using System;
using System.Collections.Generic;
using System.Text;

namespace Wamt.Protocol
{
    /// <summary>
    /// Reassembles frames from the osc stream (docs/osc.md): bundles holding /wamt/frame iid and
    /// /wamt/user/&lt;id&gt;/joint/&lt;name&gt; with nine float32; a big frame is split by user.
    /// </summary>
    public sealed class OscFrameAssembler
    {
        public const string FrameAddress = "/wamt/frame";
        public const string UserPrefix = "/wamt/user/";
        public const int MaxPending = 8;

        /// <summary>Datagrams that were not a wamt OSC bundle.</summary>
        public int Rejected { get; private set; }

        private readonly List<TrackingFrame> _pending = new List<TrackingFrame>();

        /// <summary>Feeds one datagram; returns the frame it completes, or null.</summary>
        public TrackingFrame Push(byte[] datagram, int length)
        {
            try
            {
                var frame = Read(datagram, length);
                if (frame == null)
                {
                    Rejected++;
                    return null;
                }
                if (frame.People.Count < frame.Users)
                {
                    return null;
                }
                _pending.RemoveAll(f => f.Sequence <= frame.Sequence);
                return frame;
            }
            catch (ArgumentException)
            {
                Rejected++;
                return null;
            }
        }

        private TrackingFrame Read(byte[] data, int length)
        {
            var at = 0;
            if (length < 16 || ReadString(data, length, ref at) != "#bundle")
            {
                return null;
            }
            at = 16;
            TrackingFrame frame = null;
            while (at + 4 <= length)
            {
                var end = at + 4 + Int32(data, at);
                at += 4;
                if (end > length)
                {
                    throw new ArgumentException("OSC element longer than its bundle");
                }
                var address = ReadString(data, end, ref at);
                var tags = ReadString(data, end, ref at);
                if (address == FrameAddress && tags == ",iid")
                {
                    frame = FrameFor(Int32(data, at), Int32(data, at + 4), Double(data, at + 8));
                }
                else if (frame != null && tags == ",fffffffff" && address.StartsWith(UserPrefix, StringComparison.Ordinal))
                {
                    AddJoint(frame, address, data, at);
                }
                at = end;
            }
            return frame;
        }

        private TrackingFrame FrameFor(int sequence, int users, double time)
        {
            var frame = _pending.Find(f => f.Sequence == sequence);
            if (frame == null)
            {
                frame = new TrackingFrame { Sequence = sequence, Users = users, Time = time };
                _pending.Add(frame);
                if (_pending.Count > MaxPending)
                {
                    _pending.RemoveAt(0);
                }
            }
            return frame;
        }

        private static void AddJoint(TrackingFrame frame, string address, byte[] data, int at)
        {
            var fields = address.Substring(UserPrefix.Length).Split('/');
            long id;
            var j = fields.Length == 3 && fields[1] == "joint" ? Joints.IndexOf(fields[2]) : -1;
            if (j < 0 || !long.TryParse(fields[0], out id))
            {
                return;
            }
            var pose = frame.PoseFor(id);
            pose.Positions[j] = new Vec3(Float(data, at), Float(data, at + 4), Float(data, at + 8));
            pose.Rotations[j] = new Quat(Float(data, at + 12), Float(data, at + 16), Float(data, at + 20),
                Float(data, at + 24)).Normalized();
            pose.PositionConfidence[j] = Float(data, at + 28);
            pose.RotationConfidence[j] = Float(data, at + 32);
        }

        /// <summary>An OSC string: ASCII up to a NUL, padded with NULs to a multiple of 4 bytes.</summary>
        private static string ReadString(byte[] data, int limit, ref int at)
        {
            var end = Array.IndexOf(data, (byte)0, at, limit - at);
            if (end < 0)
            {
                throw new ArgumentException("OSC string without its NUL");
            }
            var text = Encoding.ASCII.GetString(data, at, end - at);
            at = (end + 4) & ~3;
            return text;
        }

        private static int Int32(byte[] data, int at)
        {
            return (data[at] << 24) | (data[at + 1] << 16) | (data[at + 2] << 8) | data[at + 3];
        }

        private static float Float(byte[] data, int at)
        {
            return BitConverter.ToSingle(BigEndian(data, at, 4), 0);
        }

        private static double Double(byte[] data, int at)
        {
            return BitConverter.ToDouble(BigEndian(data, at, 8), 0);
        }

        // OSC is big-endian, BitConverter follows the machine (little-endian on every Unity target).
        private static byte[] BigEndian(byte[] data, int at, int count)
        {
            var bytes = new byte[count];
            Array.Copy(data, at, bytes, 0, count);
            if (BitConverter.IsLittleEndian)
            {
                Array.Reverse(bytes);
            }
            return bytes;
        }
    }
}
