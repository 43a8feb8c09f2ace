"""Sub-commands of the ``scaleframe`` command line, one module each."""

from scaleframe.commands import collect_cmd, config_cmd, data_cmd, eval_cmd, map_cmd, plugins_cmd, run_cmd

#: ``register(subparsers)`` of every sub-command, in the order ``--help`` lists them.
COMMANDS = [plugins_cmd.register, config_cmd.register, collect_cmd.register, data_cmd.register,
            map_cmd.register, run_cmd.register, eval_cmd.register]

from scaleframe.commands import world_cmd  # noqa: E402  (a command per line eases merges)

COMMANDS.append(world_cmd.register)
from scaleframe.commands import train_cmd  # noqa: E402

COMMANDS.append(train_cmd.register)
from scaleframe.commands import diagnose_cmd  # noqa: E402

COMMANDS.append(diagnose_cmd.register)
from scaleframe.commands import viz_cmd  # noqa: E402

COMMANDS.append(viz_cmd.register)
