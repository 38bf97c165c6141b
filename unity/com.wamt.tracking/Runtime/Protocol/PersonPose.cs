namespace Wamt.Protocol
{
    /// <summary>
    /// One person's joints in one frame, in wamt's world frame (metres, right-handed, Y up).
    /// Confidence 0 marks a joint the frame does not carry.
    /// </summary>
    public sealed class PersonPose
    {
        public readonly long Id;
        public readonly Vec3[] Positions = new Vec3[Joints.Count];
        public readonly Quat[] Rotations = new Quat[Joints.Count];
        public readonly float[] PositionConfidence = new float[Joints.Count];
        public readonly float[] RotationConfidence = new float[Joints.Count];

        public PersonPose(long id)
        {
            Id = id;
            for (var j = 0; j < Joints.Count; j++)
            {
                Rotations[j] = Quat.Identity;
            }
        }
    }
}
