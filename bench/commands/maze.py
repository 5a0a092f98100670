"""perdpp maze solve|show|describe|generate|list: inspect, solve, measure and make maze maps.

MAP is a paper map (map1, map2, map3; versioned map1-v0 .. map3-v1), a family
member <family>@<seed> (e.g. sparse16@3) or paper<N>@<k>, a multi-agent map (multi_cross, multi_pair: each agent solved
alone), or a map file.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from perdpp.bench.errors import UserError

if TYPE_CHECKING:  # numba loads with perdpp.envs: imported only when a verb runs
    from perdpp.envs import MazeMap
    from perdpp.envs.criteria import Measures
    from perdpp.envs.multi import MultiMap

#: Discounts the reward-optimal path is reported at (the suite's default is 0.9; the paper states none).
DESCRIBE_GAMMAS: tuple[float, ...] = (0.8, 0.9, 0.95)
PAPER_ROLE_NAMES = ("map1", "map2", "map3")  # envs.criteria.ROLES as names, without importing numba

LAYOUTS = ("uniform", "rooms")  # envs.LAYOUTS, without importing numba (a test checks they agree)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("maze", help="show, solve, generate and list maze maps")
    verbs = p.add_subparsers(dest="maze_command", metavar="ACTION")
    verbs.required = True
    map_help = (
        "a paper map (map1, map2, map3), <family>@<seed> (e.g. sparse16@3), a multi-agent map "
        "(multi_cross, multi_pair), or a map file"
    )

    solve = verbs.add_parser(
        "solve",
        help="the oracle's shortest path (fewest turns among shortest); on a multi-agent map, each agent's alone",
    )
    solve.add_argument("map", metavar="MAP", help=map_help)
    solve.add_argument("--json", action="store_true", help="print {length, turns, euclidean_length, path} as JSON")
    solve.set_defaults(func=_solve)

    show = verbs.add_parser("show", help="print the map with the optimal path as '*'; optionally draw a PNG")
    show.add_argument("map", metavar="MAP", help=map_help)
    show.add_argument("--png", metavar="FILE", help="also draw grid, start, goal and optimal path to this PNG")
    show.set_defaults(func=_show)

    desc = verbs.add_parser(
        "describe",
        help="the measures behind the paper maps' criteria C0-C6, and which hold",
        description="Density, quadrant densities, vertex-disjoint routes, start free neighbours, exact myopic "
        "success, steepest-descent end, oracle shortest path, the reward-optimal path at gamma "
        f"{', '.join(str(g) for g in DESCRIBE_GAMMAS)}, and the criteria C0-C6 of envs/maps/README.md.",
    )
    desc.add_argument("maps", nargs="+", metavar="MAP", help=map_help + ", or paper<N>@<k>")
    desc.add_argument(
        "--as",
        dest="role",
        choices=PAPER_ROLE_NAMES,
        help="check the criteria of this paper map (default: the map's own for paper maps and "
        "paper<N>@<k>; all three for any other map)",
    )
    desc.add_argument(
        "--epsilon",
        type=float,
        default=0.05,
        help="exploration rate for the reward-optimal path's success with exploration (default 0.05)",
    )
    desc.add_argument("--json", action="store_true", help="print one JSON object per map, in a list")
    desc.set_defaults(func=_describe)

    gen = verbs.add_parser("generate", help="write a generated, solvable map file")
    gen.add_argument("--height", type=int, required=True, help="rows, 4..256")
    gen.add_argument("--width", type=int, required=True, help="columns, 4..256")
    gen.add_argument("--density", type=float, required=True, help="obstacle fraction of all cells, in [0, 1)")
    gen.add_argument("--seed", type=int, required=True, help="non-negative integer; same arguments give the same map")
    gen.add_argument("--layout", choices=LAYOUTS, default="uniform", help="obstacle layout (default: uniform)")
    gen.add_argument("--out", metavar="FILE", help="write here instead of stdout")
    gen.set_defaults(func=_generate)

    lst = verbs.add_parser("list", help="list the paper maps, the multi-agent maps and the generated families")
    lst.add_argument("--json", action="store_true", help="print the list as one JSON object")
    lst.set_defaults(func=_list)


def _load(spec: str) -> MazeMap | MultiMap:
    """A single-agent map, or a multi-agent letters map (named or a file)."""
    from perdpp import envs
    from perdpp.envs import multi

    if spec in multi.multi_maps():
        return multi.load_multi_map(spec)
    try:
        return envs.load_map(spec)
    except ValueError as exc:
        try:  # a letters map file: multi-agent
            if Path(spec).is_file() and multi.is_letters_map(Path(spec).read_text(encoding="utf-8")):
                return multi.load_multi_map(spec)
        except (OSError, UnicodeDecodeError, ValueError):
            pass
        raise UserError(str(exc).splitlines()[0]) from None


def _agents(maze: MazeMap | MultiMap) -> list[tuple[str, MazeMap]]:
    """(label, single-agent map) per agent: one for a single-agent map."""
    from perdpp.envs.multi import MultiMap

    if isinstance(maze, MultiMap):
        return [(f"agent {maze.labels[i]}", maze.agent_maze(i)) for i in range(maze.num_agents)]
    return [("", maze)]


def _solve(args: argparse.Namespace) -> int:
    from perdpp import envs

    maze = _load(args.map)
    solved = [(label, one, envs.solve(one)) for label, one in _agents(maze)]
    if args.json:
        if len(solved) == 1 and not solved[0][0]:
            print(json.dumps(solved[0][2].to_dict()))
        else:
            print(
                json.dumps(
                    {
                        "map": maze.name,
                        "agents": {label.split()[-1]: sol.to_dict() for label, _, sol in solved},
                        "sum_length": sum(sol.length for _, _, sol in solved),
                    }
                )
            )
        return 0
    for label, one, sol in solved:
        head = f"{label}: " if label else f"map {maze.name}: {maze.height}x{maze.width}, "
        print(f"{head}start {one.start}, goal {one.goal} (row, col)")
        print(
            f"shortest path: {sol.length} moves, {sol.turns} turns, Euclidean length {sol.euclidean_length:.3f} cells"
        )
        print("actions: " + " ".join(envs.ACTION_NAMES[a] for a in sol.actions))
        print("path: " + " ".join(f"({r},{c})" for r, c in sol.path))
    if len(solved) > 1:
        print(
            f"map {maze.name}: {maze.num_agents} agents, each alone: sum of shortest paths "
            f"{sum(sol.length for _, _, sol in solved)} moves (a lower bound for the joint task)"
        )
    return 0


def _show(args: argparse.Namespace) -> int:
    from perdpp import envs

    maze = _load(args.map)
    if len(_agents(maze)) > 1:
        sys.stdout.write(maze.to_text())
        lengths = ", ".join(f"{label.split()[-1]} {envs.solve(one).length}" for label, one in _agents(maze))
        print(
            f"; {maze.name}: {maze.height}x{maze.width}, {maze.num_agents} agents (start upper case, goal lower "
            f"case), shortest path of each alone: {lengths} moves"
        )
        if args.png:
            raise UserError("--png draws single-agent maps only; `perdpp maze solve MAP` gives each agent's path")
        return 0
    sol = envs.solve(maze)
    if args.png:  # first, so a bad --png fails before anything is printed
        try:
            envs.render.draw_png(maze, args.png, paths={"oracle": sol.path})
        except OSError as exc:
            raise UserError(f"cannot write {args.png}: {exc.strerror or exc}") from None
    sys.stdout.write(envs.render.render_text(maze, path=sol.path))
    print(
        f"; {maze.name}: {maze.height}x{maze.width}, obstacle density {maze.density:.3f}, "
        f"oracle path {sol.length} moves, {sol.turns} turns ('*')"
    )
    if args.png:
        print(f"; wrote {args.png}")
    return 0


def _roles(spec: str, role_flag: str | None) -> tuple[int, ...]:
    from perdpp.envs import catalog, criteria

    if role_flag is not None:
        return (PAPER_ROLE_NAMES.index(role_flag) + 1,)
    own = catalog.paper_role(spec)
    return criteria.ROLES if own is None else (own,)


def _describe_one(
    spec: str, maze: MazeMap, roles: tuple[int, ...], epsilon: float, refs: tuple[Measures, Measures]
) -> dict[str, object]:
    from perdpp import envs
    from perdpp.envs import criteria

    m = criteria.measure(maze)
    sol = envs.solve(maze)
    optimal = [envs.reward_optimal(maze, g, epsilon=epsilon) for g in DESCRIBE_GAMMAS]
    checks = {f"map{r}": criteria.check(r, m, *refs) for r in roles}
    return {
        "map": spec,
        "name": maze.name,
        "source": maze.source,
        "role": envs.catalog.paper_role(spec),
        "measures": m.to_dict(),
        "shortest_path": {"length": sol.length, "turns": sol.turns},
        "reward_optimal": [{k: v for k, v in o.to_dict().items() if k != "path"} for o in optimal],
        "criteria": {
            role: {
                "all_hold": criteria.all_hold(vs),
                **{v.criterion: {"holds": v.holds, "detail": v.detail} for v in vs},
            }
            for role, vs in checks.items()
        },
    }


def _quadrant(m: dict[str, object], cell: list[int]) -> str:
    top = cell[0] < int(m["height"]) // 2  # type: ignore[call-overload]
    left = cell[1] < int(m["width"]) // 2  # type: ignore[call-overload]
    return f"{'upper' if top else 'lower'}-{'left' if left else 'right'}"


def _print_description(d: dict[str, object]) -> None:
    from perdpp.envs import criteria

    m: dict = d["measures"]  # type: ignore[assignment]
    q = m["quadrants"]
    ratio = "no obstacles elsewhere" if m["lower_left_ratio"] is None else f"{m['lower_left_ratio']:.2f}x the rest"
    print(f"{d['map']}: {m['height']}x{m['width']}, start {tuple(m['start'])}, goal {tuple(m['goal'])} (row, col)")
    print(
        f"  density {m['density']:.3f}; quadrants: upper-left {q['upper_left']:.3f}, upper-right "
        f"{q['upper_right']:.3f}, lower-left {q['lower_left']:.3f} ({ratio}), lower-right {q['lower_right']:.3f}"
    )
    print(
        f"  vertex-disjoint routes {m['routes']}; start free neighbours {m['start_free_neighbours']}; "
        f"every route enters the lower left: {'yes' if m['lower_left_forced'] else 'no'}"
    )
    print(
        f"  myopic success {m['myopic_success']:.3f} (exact; best immediate reward, ties at random, "
        f"epsilon {criteria.MYOPIC_EPSILON}, 100 moves)"
    )
    end = m["descent_end"]
    print(
        f"  steepest descent: {m['descent_moves']} moves, ends at {tuple(end)} "
        f"({'the goal' if end == m['goal'] else _quadrant(m, end) + ' quadrant'})"
    )
    sp: dict = d["shortest_path"]  # type: ignore[assignment]
    print(f"  oracle shortest path: {sp['length']} moves, {sp['turns']} turns")
    print(
        "  reward-optimal path (value iteration, the env's reward, no time limit; success with exploration "
        "within 100 moves):"
    )
    for o in d["reward_optimal"]:  # type: ignore[attr-defined]
        head = f"    gamma {o['gamma']:.2f}: "
        if o["loops"]:
            head += f"loops (a cycle of {o['cycle_length']} moves), discounted return {o['value']:.1f}"
        else:
            head += (
                f"{o['length']} moves, {o['turns']} turns, ends at the {o['outcome']}, return "
                f"{o['reward_sum']:.0f} (discounted {o['value']:.1f})"
            )
        print(head + f"; success at epsilon {o['epsilon']:g}: {o['success_with_exploration']:.3f}")
    for role, verdicts in d["criteria"].items():  # type: ignore[attr-defined]
        verdicts = dict(verdicts)
        all_hold = verdicts.pop("all_hold")
        print(f"  criteria as {role} ({'all that apply hold' if all_hold else 'not all hold'}):")
        for name, v in verdicts.items():
            mark = {True: "yes", False: "NO ", None: "n/a"}[v["holds"]]
            print(f"    {name} {mark} {v['detail']}")


def _describe(args: argparse.Namespace) -> int:
    from perdpp import envs
    from perdpp.envs import criteria

    if not 0.0 <= args.epsilon <= 1.0:
        raise UserError(f"--epsilon must be in [0, 1], got {args.epsilon}")
    mazes = [(spec, _load(spec)) for spec in args.maps]  # every map checked before anything is printed
    for spec, maze in mazes:
        if not isinstance(maze, envs.MazeMap):
            raise UserError(f"{spec}: a multi-agent map; maze describe measures single-agent maps")
    refs = (criteria.measure(envs.load_map("map1")), criteria.measure(envs.load_map("map2")))
    out = [_describe_one(spec, maze, _roles(spec, args.role), args.epsilon, refs) for spec, maze in mazes]
    if args.json:
        print(json.dumps(out))
        return 0
    for i, d in enumerate(out):
        if i:
            print()
        _print_description(d)
    return 0


def _generate(args: argparse.Namespace) -> int:
    from perdpp import envs

    try:
        maze = envs.generate(args.height, args.width, args.density, args.seed, args.layout)
    except ValueError as exc:
        raise UserError(str(exc)) from None
    text = f"; {maze.source}\n; obstacle density {maze.density:.4f}\n" + maze.to_text()
    if args.out is None:
        sys.stdout.write(text)
        return 0
    try:
        Path(args.out).write_text(text, encoding="utf-8")
    except OSError as exc:
        raise UserError(f"cannot write {args.out}: {exc.strerror or exc}") from None
    print(f"wrote {args.out} ({maze.height}x{maze.width}, density {maze.density:.4f})")
    return 0


def _list(args: argparse.Namespace) -> int:
    from perdpp import envs
    from perdpp.envs import multi

    paper = []
    latest = envs.catalog.PAPER_MAP_VERSION
    older = [n for n in envs.catalog.VERSIONED_PAPER_MAPS if not n.endswith(f"-{latest}")]
    for name in (*envs.paper_maps(), *older):
        maze = envs.load_map(name)
        paper.append(
            {
                "name": name,
                "version": name.partition("-")[2] or latest,
                "height": maze.height,
                "width": maze.width,
                "density": maze.density,
                "oracle_length": envs.solve(maze).length,
            }
        )
    paper_families = [
        {"name": f.name, "role": f.role, "description": f.description} for f in envs.PAPER_FAMILIES.values()
    ]
    multis = []
    for name in multi.multi_maps():
        mm = multi.load_multi_map(name)
        multis.append(
            {
                "name": name,
                "height": mm.height,
                "width": mm.width,
                "agents": mm.num_agents,
                "sum_oracle_length": sum(envs.solve(mm.agent_maze(i)).length for i in range(mm.num_agents)),
            }
        )
    families = [
        {
            "name": fam.name,
            "height": fam.height,
            "width": fam.width,
            "density": fam.density,
            "layout": fam.layout,
            "train_seeds": [fam.train_seeds[0], fam.train_seeds[-1]],
            "eval_seeds": [fam.eval_seeds[0], fam.eval_seeds[-1]],
            "env_id": fam.env_id,
        }
        for fam in envs.FAMILIES.values()
    ]
    if args.json:
        print(json.dumps({"paper": paper, "paper_families": paper_families, "multi": multis, "families": families}))
        return 0
    print("paper maps (envs/maps/map<N>-<version>.txt; map1..map3 name the latest version):")
    for m in paper:
        print(
            f"  {m['name']:<11} {m['version']}  {m['height']}x{m['width']}  density {m['density']:.3f}  "
            f"oracle {m['oracle_length']} moves"
        )
    print("paper families (MAP = <family>@<k>, the k-th draw meeting the map's criteria C0-C6):")
    for f in paper_families:
        print(f"  {f['name']:<11} {f['description']}; {f['name']}@0 is map{f['role']}")
    print("multi-agent maps (perdpp train --env multi, perdpp bench --preset multi):")
    for m in multis:
        print(
            f"  {m['name']:<11} {m['height']}x{m['width']}  {m['agents']} agents  "
            f"sum of each agent's oracle {m['sum_oracle_length']} moves"
        )
    print("generated families (MAP = <family>@<seed>):")
    for f in families:
        print(
            f"  {f['name']:<11} {f['height']}x{f['width']}  density {f['density']:.2f}  {f['layout']:<9}  "
            f"train seeds {f['train_seeds'][0]}..{f['train_seeds'][1]}  "
            f"eval seeds {f['eval_seeds'][0]}..{f['eval_seeds'][1]}  id {f['env_id']}"
        )
    return 0
