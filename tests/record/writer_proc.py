"""A recorder process for the crash tests: ``python writer_proc.py PATH MODE CHUNK_SIZE``.

MODE ``pause``: write 60 control steps of the synthetic stack, print ``durable D written W``, then wait
on stdin (to be killed or signalled).  MODE ``loop``: keep writing (paced at about 1 000 steps/s),
printing ``durable D written W`` each time a chunk reaches the file.  Message k has log time k [ns].
"""

from __future__ import annotations

import sys
import time
from itertools import count

from record_helpers import stack_messages

from xt28_msgs_py.mcap_record import Recorder, finish_on_signals


def main() -> None:
    path, mode, chunk = sys.argv[1], sys.argv[2], int(sys.argv[3])
    rec = Recorder(path, chunk_size=chunk)
    k = 0
    durable = 0
    with finish_on_signals(rec):
        for i in count():
            if mode == "pause" and i == 60:
                break
            for topic, msg, qos in stack_messages(i):
                rec.write(topic, msg, qos=qos, log_time_ns=k)
                k += 1
            if rec.messages_durable != durable:
                durable = rec.messages_durable
                if mode == "loop":
                    print(f"durable {durable} written {rec.messages_written}", flush=True)
            if mode == "loop":
                time.sleep(0.001)
        print(f"durable {rec.messages_durable} written {rec.messages_written}", flush=True)
        sys.stdin.readline()


if __name__ == "__main__":
    try:
        main()
    except KeyboardInterrupt:  # SIGINT, after finish_on_signals closed the file
        sys.exit(130)
