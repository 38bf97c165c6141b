using UnityEngine;
using Wamt.Protocol;

namespace Wamt.Tracking
{
    /// <summary>A person's joints as spheres joined by lines, in this transform's parent space.</summary>
    public sealed class StickFigure : MonoBehaviour
    {
        public WamtReceiver receiver;
        public long personId = -1;
        public float jointRadius = 0.04f;
        public Material material;

        private readonly Transform[] _joints = new Transform[Joints.Count];
        private readonly LineRenderer[] _bones = new LineRenderer[Joints.Count];

        private void Start()
        {
            for (var j = 0; j < Joints.Count; j++)
            {
                var sphere = GameObject.CreatePrimitive(PrimitiveType.Sphere);
                sphere.name = Joints.Names[j];
                sphere.transform.SetParent(transform, false);
                sphere.transform.localScale = Vector3.one * (2f * jointRadius);
                _joints[j] = sphere.transform;
                if (Joints.Parents[j] < 0)
                {
                    continue;
                }
                var line = sphere.AddComponent<LineRenderer>();
                line.useWorldSpace = false;
                line.widthMultiplier = 0.5f * jointRadius;
                line.sharedMaterial = material;
                _bones[j] = line;
            }
        }

        private void Update()
        {
            TrackedPerson person;
            if (receiver == null || !receiver.People.People.TryGetValue(personId, out person))
            {
                return;
            }
            for (var j = 0; j < Joints.Count; j++)
            {
                var p = person.Positions[j];
                _joints[j].gameObject.SetActive(person.HasPosition[j]);
                _joints[j].localPosition = new Vector3(p.X, p.Y, p.Z);
            }
            for (var j = 0; j < Joints.Count; j++)
            {
                if (_bones[j] == null)
                {
                    continue;
                }
                // The line lives on the child joint's sphere: from it to its parent, in its own space.
                var parent = _joints[Joints.Parents[j]].localPosition - _joints[j].localPosition;
                _bones[j].SetPositions(new[] { Vector3.zero, parent / (2f * jointRadius) });
            }
        }
    }
}
