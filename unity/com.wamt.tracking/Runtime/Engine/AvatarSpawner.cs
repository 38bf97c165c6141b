using System.Collections.Generic;
using UnityEngine;

namespace Wamt.Tracking
{
    /// <summary>
    /// One avatar per tracked person: instantiates the prefab (a humanoid with a HumanoidDriver,
    /// or a StickFigure) under this transform, the tracking space, and destroys it when they leave.
    /// </summary>
    public sealed class AvatarSpawner : MonoBehaviour
    {
        public WamtReceiver receiver;
        public GameObject avatarPrefab;

        private readonly Dictionary<long, GameObject> _avatars = new Dictionary<long, GameObject>();

        private void OnEnable()
        {
            receiver.PersonAdded += Add;
            receiver.PersonRemoved += Remove;
        }

        private void OnDisable()
        {
            receiver.PersonAdded -= Add;
            receiver.PersonRemoved -= Remove;
        }

        private void Add(long id)
        {
            var avatar = Instantiate(avatarPrefab, transform);
            avatar.name = "Person " + id;
            foreach (var driver in avatar.GetComponentsInChildren<HumanoidDriver>())
            {
                driver.receiver = receiver;
                driver.personId = id;
                driver.trackingSpace = transform;
            }
            foreach (var figure in avatar.GetComponentsInChildren<StickFigure>())
            {
                figure.receiver = receiver;
                figure.personId = id;
            }
            _avatars[id] = avatar;
        }

        private void Remove(long id)
        {
            GameObject avatar;
            if (_avatars.TryGetValue(id, out avatar))
            {
                _avatars.Remove(id);
                Destroy(avatar);
            }
        }
    }
}
