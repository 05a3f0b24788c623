"""``mcdea-sim recover``: rebuild a truncated or damaged recording (after a crash).

Errors are :class:`~mcdea_sim.recording.bag.RecordingError` (a
``ConfigError``): ``mcdea-sim`` prints the message and exits with code 2.
"""

from __future__ import annotations

from pathlib import Path

from .. import status
from ..outputs import check_output_path, check_space
from .base import Command


class RecoverCommand(Command):
    name = "recover"
    position = 100
    help = "rebuild a truncated recording (after a crash)"
    description = ("Copy every complete record of a truncated or damaged recording into a new, "
                   "indexed one (OUTPUT.mcap or a bag directory with metadata.yaml), written under "
                   "a temporary name and renamed when complete.")

    def add_arguments(self, p) -> None:
        p.add_argument("input", help="the damaged recording (.mcap file or bag directory)")
        p.add_argument("output", help="the new recording: NAME.mcap or a new bag directory")
        p.add_argument("--force", action="store_true", help="replace an existing OUTPUT.mcap")
        p.add_argument("--json", action="store_true", help="print JSON")

    def run(self, args) -> int:
        from ..recording.bag import RecordingError  # the recording package: only here
        from ..recording.recover import recover

        out = Path(args.output)
        if out.suffix == ".mcap" or not out.exists():
            # checked before the input is read; recover checks an existing bag directory itself
            check_output_path("OUTPUT", out)
            if out.exists() and out.resolve() == Path(args.input).resolve():
                raise RecordingError(f"OUTPUT {out}: is the input; write the recovered copy elsewhere")
            if out.exists() and not args.force:
                raise RecordingError(f"OUTPUT {out}: exists; add --force to replace it")
            check_space("OUTPUT", out, _size(args.input))
        result = recover(args.input, args.output, force=args.force)
        if args.json:
            print(status.dumps(result))
            return 0
        state = "was complete" if result["complete_input"] else f"not complete: {result['stopped_at']}"
        print(f"{args.output}: {result['messages']} messages recovered, log time "
              f"{result['start_time_ns'] / 1e9:.6f} .. {result['end_time_ns'] / 1e9:.6f} s "
              f"(input {state})")
        if result["skipped_regions"] or result["dropped_messages_undefined_channel"]:
            print(f"skipped {result['skipped_bytes']} damaged bytes in {result['skipped_regions']} "
                  f"region(s): {result['skipped_chunks']} chunks with "
                  f"{result['skipped_messages_indexed']} messages (per their indexes); "
                  f"{result['dropped_messages_undefined_channel']} messages on channels defined "
                  "nowhere intact")
            for line in result["damage"]:
                print(f"  {line}")
        return 0


def _size(path: str) -> int:
    """Bytes of a recording (file or directory) to copy."""
    p = Path(path)
    try:
        if p.is_dir():
            return sum(f.stat().st_size for f in p.iterdir() if f.is_file())
        return p.stat().st_size
    except OSError:
        return 0
