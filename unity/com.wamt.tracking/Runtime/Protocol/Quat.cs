namespace Wamt.Protocol
{
    /// <summary>A unit quaternion, components in the order x, y, z, w (w the scalar part).</summary>
    public struct Quat
    {
        public float X, Y, Z, W;

        public static readonly Quat Identity = new Quat(0f, 0f, 0f, 1f);

        public Quat(float x, float y, float z, float w)
        {
            X = x;
            Y = y;
            Z = z;
            W = w;
        }

        /// <summary>This quaternion scaled to unit length (the stream rounds components).</summary>
        public Quat Normalized()
        {
            var n = (float)System.Math.Sqrt(X * X + Y * Y + Z * Z + W * W);
            return n > 0f ? new Quat(X / n, Y / n, Z / n, W / n) : Identity;
        }
    }
}
