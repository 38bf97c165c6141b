namespace Wamt.Protocol
{
    /// <summary>
    /// wamt's world is right-handed with Y up; Unity's is left-handed with Y up. Mirroring Z
    /// converts one into the other: positions (x, y, z) -> (x, y, -z), rotations
    /// (x, y, z, w) -> (-x, -y, z, w). wamt's rest pose (a T-pose facing +Z) then faces -Z in
    /// Unity, half a turn from a Unity avatar's T-pose: drivers add that turn (RestTurnY).
    /// </summary>
    public static class Handedness
    {
        /// <summary>Half a turn about +Y: from a Unity T-pose (facing +Z) to wamt's rest in Unity axes.</summary>
        public static readonly Quat RestTurnY = new Quat(0f, 1f, 0f, 0f);

        public static Vec3 ToUnity(Vec3 p)
        {
            return new Vec3(p.X, p.Y, -p.Z);
        }

        public static Quat ToUnity(Quat q)
        {
            return new Quat(-q.X, -q.Y, q.Z, q.W);
        }
    }
}
