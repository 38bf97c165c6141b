namespace Wamt.Protocol
{
    /// <summary>
    /// A person as avatars see it, in Unity's axes: the last known value of every joint. A joint
    /// the latest frame did not track keeps its previous value; HasRotation stays false until a
    /// value arrives, and drivers keep the bone's rest pose until then.
    /// </summary>
    public sealed class TrackedPerson
    {
        public readonly long Id;
        /// <summary>Sequence of the last frame that carried this person.</summary>
        public long Sequence = -1;
        public readonly Vec3[] Positions = new Vec3[Joints.Count];
        public readonly Quat[] Rotations = new Quat[Joints.Count];
        public readonly bool[] HasPosition = new bool[Joints.Count];
        public readonly bool[] HasRotation = new bool[Joints.Count];

        public TrackedPerson(long id)
        {
            Id = id;
            for (var j = 0; j < Joints.Count; j++)
            {
                Rotations[j] = Quat.Identity;
            }
        }

        public void Update(PersonPose pose, long sequence)
        {
            Sequence = sequence;
            for (var j = 0; j < Joints.Count; j++)
            {
                if (pose.PositionConfidence[j] > 0f)
                {
                    Positions[j] = Handedness.ToUnity(pose.Positions[j]);
                    HasPosition[j] = true;
                }
                if (pose.RotationConfidence[j] > 0f)
                {
                    Rotations[j] = Handedness.ToUnity(pose.Rotations[j]);
                    HasRotation[j] = true;
                }
            }
        }
    }
}
