"""Does a mutated tree still build? Run inside the copy (`python -m asmcgen.mutation.viability
KIND DIR`), so that it uses the copy's templates and firmware: exit 0 if it builds, 1 if not.

A mutant that does not build is neither killed nor survived: no test could run it.

- `template`: every shipped configuration generates, and each generated `.c` and the batch
  runner compile with the project's flags (warnings are errors there, as in the generated
  Makefile);
- `firmware`: the firmware of `firmware_stub/` builds for the host around the shipped AR.Drone
  configuration.
"""

from __future__ import annotations

import sys
from pathlib import Path

from .. import tools


def _compile(files: list[Path], include: Path) -> None:
    from ..build import host_compiler
    from ..codegen.render import C_OPTIMIZE, C_STANDARD, C_WARNINGS

    for f in files:
        tools.run(
            [
                host_compiler(),
                C_STANDARD,
                *C_WARNINGS,
                C_OPTIMIZE,
                f"-I{include}",
                "-c",
                str(f),
                "-o",
                "/dev/null",
            ],
            what=f"compiling {f.name}",
        )


def templates(out: Path) -> None:
    from .. import batch, laws, pipeline
    from ..codegen.render import write_atomically
    from ..config import shipped_config_path

    for name in ("asmc", "lqr", "adrc", "ardrone2"):
        cfg = laws.load_config(shipped_config_path(name))
        _, files = pipeline.generate(cfg)
        write_atomically(files, out / name, replace_foreign=True)
        _compile(sorted((out / name).glob("*.c")), out / name)
        if name == "asmc":
            runner = out / name / "asmc_batch.c"
            runner.write_text(batch.runner_source(cfg))
            _compile([runner], out / name)


def firmware(out: Path) -> None:
    from .. import firmware as fw
    from .. import laws
    from ..config import shipped_config_path

    fw.build(laws.load_config(shipped_config_path("ardrone2")), "host", out)


def main(argv: list[str]) -> int:
    kind, out = argv[0], Path(argv[1])
    try:
        {"template": templates, "firmware": firmware}[kind](out)
    except Exception as exc:  # any failure to build is the verdict, not a crash of the tool
        print(f"does not build: {type(exc).__name__}: {exc}"[:2000], file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
