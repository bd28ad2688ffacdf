#!/usr/bin/python3
"""Builds ros/eventpoint_msgs with ROS 2's own interface tools, as `colcon build` does
for a message package's C interfaces: each .msg through rosidl_adapter to IDL, the IDL
through rosidl_parser and rosidl_generator_c to C, and the C compiled and run (gcc,
against rosidl_runtime_c and rcutils). The tools are Debian's ROS 2 packages (rosidl
3.3.1, the Humble release: python3-rosidl, rosidl-generator-c-cpp, which scripts/setup
installs); they run on Debian's own python3. std_msgs/Header and builtin_interfaces/Time,
which Debian does not package, are generated from their standard definitions beside it.

    rosidl_build.py PACKAGE_DIR WORK_DIR      prints one line per message built
"""
import json
import pathlib
import subprocess
import sys

from rosidl_adapter.msg import convert_msg_to_idl
from rosidl_generator_c import generate_c

RESOURCE = pathlib.Path("/usr/share/rosidl_generator_c/resource")
# The standard definitions our messages depend on (ROS 2 Humble's, comments left out).
STANDARD = {
    "builtin_interfaces": {"Time": "int32 sec\nuint32 nanosec\n"},
    "std_msgs": {"Header": "builtin_interfaces/Time stamp\nstring frame_id\n"},
}


def camel_to_snake(name):
    out = ""
    for i, c in enumerate(name):
        if c.isupper() and i > 0 and (not name[i - 1].isupper() or (i + 1 < len(name) and name[i + 1].islower())):
            out += "_"
        out += c.lower()
    return out


def main(package_dir, work):
    packages = {}
    for name, messages in STANDARD.items():
        msg_dir = work / "src" / name / "msg"
        msg_dir.mkdir(parents=True, exist_ok=True)
        for message, text in messages.items():
            (msg_dir / f"{message}.msg").write_text(text)
        packages[name] = work / "src" / name
    packages["eventpoint_msgs"] = package_dir
    gen = work / "gen"
    built = []
    for name, src in packages.items():
        idl_dir = work / "idl" / name / "msg"
        idl_dir.mkdir(parents=True, exist_ok=True)
        messages = sorted((src / "msg").glob("*.msg"))
        for m in messages:
            convert_msg_to_idl(src, name, m.relative_to(src), idl_dir)
        arguments = {
            "package_name": name,
            "output_dir": str(gen / name),
            "template_dir": str(RESOURCE),
            "idl_tuples": [f"{work / 'idl' / name}:msg/{m.stem}.idl" for m in messages],
            "target_dependencies": [],
        }
        arguments_file = work / f"{name}.json"
        arguments_file.write_text(json.dumps(arguments))
        generate_c(str(arguments_file))
        # What the package's CMake configures beside the generated code.
        visibility = (RESOURCE / "rosidl_generator_c__visibility_control.h.in").read_text()
        visibility = visibility.replace("@PROJECT_NAME_UPPER@", name.upper()).replace("@PROJECT_NAME@", name)
        (gen / name / "msg" / "rosidl_generator_c__visibility_control.h").write_text(visibility)
        built += [(name, m.stem) for m in messages]

    # A program that creates, copies and destroys every eventpoint message.
    ours = [m for (p, m) in built if p == "eventpoint_msgs"]
    program = ["#include <stdio.h>"]
    program += [f"#include \"eventpoint_msgs/msg/{camel_to_snake(m)}.h\"" for m in ours]
    program.append("int main(void) {")
    for m in ours:
        t = f"eventpoint_msgs__msg__{m}"
        program += [
            "  {",
            f"    {t} *a = {t}__create(); {t} *b = {t}__create();",
            f"    if (!a || !b || !{t}__copy(a, b) || !{t}__are_equal(a, b)) return 1;",
            f"    {t}__destroy(a); {t}__destroy(b); printf(\"built eventpoint_msgs/msg/{m}\\n\");",
            "  }",
        ]
    program += ["  return 0;", "}"]
    (work / "main.c").write_text("\n".join(program) + "\n")
    sources = [str(s) for s in gen.rglob("*__functions.c")] + [str(work / "main.c")]
    includes = ["-I", str(gen)] + [
        f"-I/usr/include/{d}" for d in ("rosidl_runtime_c", "rosidl_typesupport_interface", "rcutils")
    ]
    binary = work / "messages"
    cc = ["gcc", "-std=c11", "-Wall", "-Werror", *includes, *sources, "-o", str(binary),
          "-lrosidl_runtime_c", "-lrcutils"]
    subprocess.run(cc, check=True)
    subprocess.run([str(binary)], check=True)


if __name__ == "__main__":
    main(pathlib.Path(sys.argv[1]).absolute(), pathlib.Path(sys.argv[2]).absolute())
