using System.Collections.Concurrent;
using System.Collections.Generic;
using System.Net;
using System.Net.Sockets;
using System.Threading;
using UnityEngine;
using Wamt.Protocol;

namespace Wamt.Tracking
{
    /// <summary>
    /// Receives the wamt stream on a background thread and applies complete frames on the main
    /// thread, so that Transforms are only touched there. Defaults match `wamt serve`: udp-json on 7000.
    /// </summary>
    public sealed class WamtReceiver : MonoBehaviour
    {
        public enum StreamFormat { UdpJson, Osc }

        public StreamFormat format = StreamFormat.UdpJson;
        [Tooltip("0 = the format's default: 7000 for udp-json, 9000 for osc")]
        public int port;
        [Tooltip("Seconds without a complete frame after which everyone is removed")]
        public float silenceSeconds = 1f;

        public readonly PeopleTable People = new PeopleTable();
        public event System.Action<long> PersonAdded;
        public event System.Action<long> PersonRemoved;

        private readonly ConcurrentQueue<byte[]> _datagrams = new ConcurrentQueue<byte[]>();
        private readonly List<long> _added = new List<long>();
        private readonly List<long> _removed = new List<long>();
        private JsonFrameAssembler _json;
        private OscFrameAssembler _osc;
        private UdpClient _socket;
        private Thread _thread;
        private float _lastFrameTime;

        public int Port => port > 0 ? port : (format == StreamFormat.UdpJson ? 7000 : 9000);

        private void OnEnable()
        {
            _json = new JsonFrameAssembler();
            _osc = new OscFrameAssembler();
            _socket = new UdpClient(new IPEndPoint(IPAddress.Any, Port));
            _thread = new Thread(Receive) { IsBackground = true, Name = "wamt receiver" };
            _thread.Start();
        }

        private void OnDisable()
        {
            // Closing the socket ends the blocking Receive call and with it the thread.
            _socket.Close();
            _thread.Join(500);
        }

        private void Receive()
        {
            var from = new IPEndPoint(IPAddress.Any, 0);
            try
            {
                while (true)
                {
                    _datagrams.Enqueue(_socket.Receive(ref from));
                }
            }
            catch (System.ObjectDisposedException)
            {
            }
            catch (SocketException)
            {
            }
        }

        private void Update()
        {
            byte[] datagram;
            for (var i = 0; i < 1024 && _datagrams.TryDequeue(out datagram); i++)
            {
                var frame = format == StreamFormat.UdpJson
                    ? _json.Push(datagram, datagram.Length)
                    : _osc.Push(datagram, datagram.Length);
                if (frame != null)
                {
                    People.Apply(frame, _added, _removed);
                    _lastFrameTime = Time.unscaledTime;
                }
            }
            if (People.People.Count > 0 && Time.unscaledTime - _lastFrameTime > silenceSeconds)
            {
                People.Clear(_removed);
            }
            Announce();
        }

        private void Announce()
        {
            foreach (var id in _removed)
            {
                PersonRemoved?.Invoke(id);
            }
            foreach (var id in _added)
            {
                PersonAdded?.Invoke(id);
            }
            _removed.Clear();
            _added.Clear();
        }
    }
}
