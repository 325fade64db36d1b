"""Recording the graph the way ``ros2 bag record`` does (``recorder_node``, rclpy) and
reading, analysing and repairing the bags (``bag``, no rclpy).

The recorder's parts: ``topic_table`` (what is recorded), ``qos`` (the QoS mapping),
``cdr_peek`` (stamps read from CDR), ``sink`` (the bag and its counts), ``taker`` (the
take/write loop), ``fast_mcap`` (the patched writer), ``bag_diagnostics``.

What it records: every topic of the contract in :mod:`rehab_msgs_py.topics`
(``rehab_recording.topic_table.TOPIC_TABLE``, a static table of names and types).  A
topic gets a
connection in the bag when its publishers are seen (their offered QoS and type
hash go into metadata.yaml, as rosbag2 does) or when its first message arrives.

* **Taps on the wall clock.**  There the per-tick topics that our own nodes write are
  not read over DDS: each node copies the bytes it publishes into a ring in /dev/shm
  (``rehab_node_base.tap``, 8 s deep; ``runtime.tap_dir`` / ``runtime.tap_topics``, set by
  bringup), and the taker reads the rings with its batch.  Their receive time is the
  time the writer published them (its wall clock).  A keep-last-1 writer's DDS reader
  loses what arrives while it is not scheduled, and the recorder runs below the control
  path (docs/reference/clocks.md, "The recorder").
* **No loss in lockstep.**  Subscriptions are RELIABLE + KEEP_ALL (latched topics
  TRANSIENT_LOCAL; on the wall clock the per-tick ones are BEST_EFFORT, as their
  keep-last-1 writers could repair nothing: ``taker.subscribe_all``).  They belong to a
  helper node that no executor spins: a taker thread waits on them with its own wait
  set, lets ``runtime.batch_period_s`` of messages collect, takes them all, orders them
  by reception time and writes them (in a composed process the executor does the same
  from a timer instead, so no second Python thread competes for the GIL).  Taking in
  batches costs about half the CPU of one executor callback per message.  A managed
  node, its activation completes only once each per-tick subscription is matched to its
  publisher (plus ``runtime.ready_grace_s`` so the publishers match it too), and
  bringup activates the plant, which starts time, after it.
* **Receive time.**  Each message is stored with the time it was received, as
  rosbag2 does.  With ``runtime.clock: sim`` that is *sim* time: the newest /clock
  value received before it (what ``ros2 bag record --use-sim-time`` does, but from
  the recorder's own reliable /clock subscription rather than rclpy's best-effort,
  depth-1 one).  ``ros2 bag play`` then replays a run at its simulated pace,
  consistent with the recorded /clock topic.  A tick's sample, published just
  before its /clock, carries the previous tick's time; messages before the first
  tick carry 0.  With ``runtime.clock: wall`` it is the DDS reception time on the
  recorder's wall clock (ns since the epoch: the system time at its start, advanced
  by the monotonic clock, rehab_node_base.wall_clock), so a step of the system
  clock (NTP) neither bends the bag's times nor piles messages on one instant.
  Times never decrease in file order.
* **Losses are counted, never silent.**  Each per-tick topic has one publisher, so
  a gap in the DDS publication sequence numbers is a message lost before the
  recorder (counted as it happens, with a warning); at the end each per-tick topic
  must hold as many messages as the plant published (/rehab/run_info).  Both are on
  /diagnostics (status ``rehab/recorder/bag``), in the bag's custom data and in the
  ``recording`` object of the summary.  Falling behind is reported too: the time
  the oldest message of a batch waited (``lag_ms``) is on /diagnostics, with a
  warning above ``runtime.lag_warn_s``.
* **Clean close** on SIGINT/SIGTERM: the recorder keeps taking messages until its
  subscriptions have been idle for ``runtime.drain_idle_s`` (at most
  ``runtime.drain_max_s``), then writes the rest, its statistics and metadata.yaml
  (a second signal skips the wait).  bringup stops it after the other nodes.
* **SIGKILL**: the writer closes an MCAP chunk and flushes the file every
  ``runtime.flush_period_s`` (0.5 s), so a killed recorder loses at most the last
  half second.  ``scripts/repair_bag.py BAG`` rebuilds the MCAP summary and
  metadata.yaml from what is on disk.

* **Split and full-disk**: ``runtime.max_bag_duration_s`` / ``runtime.max_bag_size_mb``
  (``bringup.py --max-bag-duration / --max-bag-size``) split the bag into
  ``<bag>_<i>.mcap`` files listed in metadata.yaml; a write that fails (a full disk)
  closes the bag at its last complete chunk and records a ``recording_stopped``
  safety event, and the run goes on (``bag_files``).

Besides ``metadata.yaml`` and ``<bag>.mcap`` the bag directory holds
``rehab_run.json`` (the run settings, written at start so a killed recording still
has them) and ``params.yaml`` (a copy of ``runtime.params_file``, bringup's merged
parameter file).  The same texts are in metadata.yaml's ``custom_data``
(``rehab.run``, ``rehab.params_yaml``), with the recorder's statistics
(``rehab.recorder``).
"""
