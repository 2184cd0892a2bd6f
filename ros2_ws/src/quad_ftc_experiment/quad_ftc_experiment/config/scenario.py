"""Scenario files and the complete, effective parameters of every node of a run.

A scenario (``scenarios/<name>.yaml``) describes an experiment by files, not code::

    description: text
    duration: 170.0            # sim time [s]
    seed: 0                    # plant noise seed
    controllers: [iifc, smc]   # one run per controller (default: iifc, smc)
    record: true               # run the recorder
    fault_schedule:            # quad_ftc_fault schedule (faults.py format), or
      faults: [...]
    # fault_schedule_file: path relative to the scenario file
    params_files:              # profiles per node, applied in order: a name in the package's
      plant: [plant_rig.yaml]  #   installed config/ or a path relative to the scenario
      controller: [controller_rig.yaml]
    nodes:                     # per-node parameter overrides (ros__parameters), applied last
      plant: {...}
      controller: {...}
      injector: {...}
    controller_variants:       # optional: named controllers, a registered one and its overrides
      smc_phi_0_05: {controller: smc, boundary_layer_width: 0.05}
    variants:                  # optional: named variants (e.g. plant profiles) of the scenario,
      rig: {seed: 1, params_files: {...}, nodes: {...}, controllers: [...]}
    link:                      # optional: the link node between plant and controller, its
      seed: 7                  #   parameters (quad_ftc_experiment.nodes.link), a direction's
      imu: {delay_s: 0.005}    #   impairment under imu / thrust_cmd; none impaired: no link
      thrust_cmd: {loss_model: bernoulli, loss_prob: 0.1}

``controllers`` entries are registered controller names (:func:`quad_ftc_control.registry.names`:
``iifc``, ``iifc_control_law``, ``smc``, ``pid``, ``indi``, ``oracle`` and any plug-in's),
``module:Class``, or names of ``controller_variants``; a run's directory and its report column are
named after the entry.

The controller settings of the scenario (its ``params_files`` and ``nodes`` for ``controller``)
are shared by all its controllers: each run takes those its core declares. A key that another of
the scenario's controllers declares is left out (``pid`` has no ``observer_regressor``); a key that
none declares is kept, for the node to refuse by name. A controller variant's own overrides are
for its core alone and are never left out.

:func:`effective_parameters` resolves, for one run, every declared parameter of every node: the
node's defaults (its parameter dataclasses), then its profile files, then the scenario's overrides
and what the launcher sets (duration, seed, time mode, ...). The launcher gives each node exactly
that one complete file, the bag stores it, and an offline re-run or a headless case builds its
cores from it (:func:`core_parameters`): one configuration, whoever flies it.
"""

from __future__ import annotations

import copy
from pathlib import Path

import yaml

from quad_ftc_common.link import DIRECTIONS, JITTER_BOUND, LinkParams, LinkRelaySettings
from quad_ftc_common.params import (
    ParamError,
    as_mapping,
    defaults,
    fill_dataclass,
    params_for_node,
)
from quad_ftc_common.topics import CONTROL_QOS
from quad_ftc_control import registry
from quad_ftc_experiment.config import paths

NODES = (  # (name, package, executable); started in this order (the plant last)
    ('injector', 'quad_ftc_fault', 'injector_node'),
    ('controller', 'quad_ftc_control', 'controller_node'),
    ('plant', 'quad_ftc_sim', 'plant_node'),
)
NODE_NAMES = tuple(n for n, _, _ in NODES)
PACKAGE_OF = {n: pkg for n, pkg, _ in NODES}
SCENARIO_KEYS = {
    'description',
    'duration',
    'seed',
    'controllers',
    'record',
    'fault_schedule',
    'fault_schedule_file',
    'nodes',
    'params_files',
    'startup_timeout',
    'variants',
    'controller_variants',
    'hosts',
    'link',
    'control_qos',
}
LINK_NODE = ('link', 'quad_ftc_experiment', 'link_node')  # (name, package, executable)
LINK_DIRECTIONS = tuple(prefix for prefix, *_ in DIRECTIONS)  # parameter prefixes: imu, thrust_cmd
# with a link and no lockstep_resend_s of the scenario's: the plant re-sends an unanswered sample
# this long after the link's longest round trip (a lost sample or command costs about that much
# wall time; a re-send before the answer could be back would only add traffic)
LINK_RESEND_MARGIN_S = 0.05
# where the nodes run: all on one host, or the controller in a network namespace of its own
# joined to the plant's side by a veth pair (quad_ftc_experiment.host.netns)
HOSTS_MODES = ('local', 'split')
# A variant replaces these keys of the scenario for its runs; its ``controllers`` narrows the
# scenario's list (a variant that only makes sense for one controller).
VARIANT_KEYS = {'description', 'seed', 'params_files', 'nodes', 'controllers'}
CLOCK_RATE = 100.0  # /clock rate [Hz] the launcher asks of the plant (see run_overrides)
DEFAULT_CONTROLLERS = ('iifc', 'smc')  # what a scenario without ``controllers`` flies: the paper's


class ScenarioError(ValueError):
    """A scenario file is invalid; the message (one line) names the file and what is wrong."""


def parameter_classes(node: str, controller: str | None = None) -> tuple:
    """The parameter dataclasses a node declares (its parameters are their fields; for the
    controller node, of the registered ``controller`` (default: iifc): its core's params dataclass,
    whose field ``controller`` the registration sets instead, and ControllerNodeSettings)."""
    if node == 'plant':
        from quad_ftc_sim.plant import PlantParams
        from quad_ftc_sim.protocol import PlantNodeSettings

        return (PlantNodeSettings, PlantParams)
    if node == 'controller':
        from quad_ftc_control.supervisor import ControllerNodeSettings

        registration = registry.resolve(controller or registry.DEFAULT_CONTROLLER)
        return (registration.params, ControllerNodeSettings)
    if node == 'injector':
        from quad_ftc_fault.faults import InjectorSettings

        return (InjectorSettings,)
    raise KeyError(f'unknown node {node!r}; known: {", ".join(NODE_NAMES)}')


def node_defaults(node: str, controller: str | None = None) -> dict:
    """Every parameter of ``node`` with its default, as ROS params YAML values (lists, not
    tuples); for the controller node, that of the registered ``controller`` (default: iifc):
    ``controller``, its core's parameters, the node's settings
    (:func:`quad_ftc_control.registry.node_parameters`)."""
    if node == 'controller':
        registration = registry.resolve(controller or registry.DEFAULT_CONTROLLER)
        values = registry.node_parameters(registration)
    else:
        values = {}
        for cls in parameter_classes(node):
            values.update(defaults(cls))
    return {k: list(v) if isinstance(v, tuple) else v for k, v in values.items()}


def check_controller(path, name: str, known_names) -> None:
    """ScenarioError (one line) unless ``name`` is one of ``known_names`` or resolves in the
    registry (a registered name, ``module:Class``)."""
    if name in known_names:
        return
    try:
        registry.resolve(name)
    except registry.ControllerNotFound as exc:
        raise ScenarioError(f'{path}: {exc}') from None


# ----- files ------------------------------------------------------------------------------------
def scenario_path(name_or_path: str) -> Path:
    p = Path(name_or_path)
    if p.suffix in ('.yaml', '.yml') or p.exists():
        if not p.is_file():
            raise ScenarioError(f'scenario file {p} does not exist')
        return p.resolve()
    folder = paths.scenarios_dir()
    cand = folder / f'{name_or_path}.yaml'
    if not cand.is_file():
        known = sorted(x.stem for x in folder.glob('*.yaml'))
        raise ScenarioError(
            f'unknown scenario {name_or_path!r}; known: {", ".join(known)} (or give a path)'
        )
    return cand


def resolve_params_files(path: Path, params_files) -> dict:
    """``{node: [file, ...]}`` with each name resolved to an absolute path (the scenario's folder,
    then the package's installed ``config/``)."""
    if not isinstance(params_files, dict) or set(params_files) - set(NODE_NAMES):
        raise ScenarioError(
            f'{path}: params_files must map plant/controller/injector to lists of files'
        )
    resolved = {}
    for node, files in params_files.items():
        files = [files] if isinstance(files, str) else list(files or [])
        out = []
        for f in files:
            cands = [Path(f) if Path(f).is_absolute() else path.parent / f]
            try:
                cands.append(paths.share(PACKAGE_OF[node]) / 'config' / f)
            except (LookupError, ValueError):  # package not installed: only the scenario's folder
                pass
            hit = next((c for c in cands if c.is_file()), None)
            if hit is None:
                raise ScenarioError(
                    f'{path}: params file {f!r} for {node} not found (looked in '
                    f'{", ".join(str(c.parent) for c in cands)})'
                )
            out.append(str(hit.resolve()))
        resolved[node] = out
    return resolved


def load_scenario(name_or_path: str) -> dict:
    """Read and check a scenario YAML; returns it with defaults filled in and files resolved."""
    path = scenario_path(name_or_path)
    try:
        text = path.read_text()
        doc = yaml.safe_load(text) or {}
    except yaml.YAMLError as exc:
        raise ScenarioError(f'{path}: invalid YAML: {str(exc).splitlines()[0]}') from None
    if not isinstance(doc, dict):
        raise ScenarioError(f'{path}: expected a mapping at the top level')
    unknown = sorted(set(doc) - SCENARIO_KEYS)
    if unknown:
        raise ScenarioError(f'{path}: unknown key(s) {unknown}; accepted: {sorted(SCENARIO_KEYS)}')
    doc.setdefault('duration', 10.0)
    doc.setdefault('seed', 0)
    doc.setdefault('controllers', list(DEFAULT_CONTROLLERS))
    doc.setdefault('record', True)
    doc.setdefault('nodes', {})
    doc.setdefault('startup_timeout', 60.0)
    doc.setdefault('hosts', 'local')
    if doc['hosts'] not in HOSTS_MODES:
        raise ScenarioError(f'{path}: hosts: {doc["hosts"]!r}; accepted: {", ".join(HOSTS_MODES)}')
    if not isinstance(doc['nodes'], dict) or set(doc['nodes']) - set(NODE_NAMES):
        raise ScenarioError(
            f'{path}: nodes must map plant/controller/injector to parameter overrides'
        )
    known = _check_controllers(path, doc)
    if 'link' in doc:  # (absent: no key added, the scenario's dict is today's)
        doc['link'] = check_link(path, doc['link'])
    if doc.get('control_qos', 'reliable') not in CONTROL_QOS:
        raise ScenarioError(
            f'{path}: control_qos: {doc["control_qos"]!r}; accepted: {", ".join(CONTROL_QOS)}'
        )
    doc['params_files'] = resolve_params_files(path, doc.get('params_files', {}))
    variants = doc.get('variants')
    if variants is not None:
        if not isinstance(variants, dict) or not variants:
            raise ScenarioError(
                f'{path}: variants must map names to {{params_files, nodes, seed, description}}'
            )
        for vname, v in variants.items():
            v = {} if v is None else v
            if not isinstance(v, dict) or set(v) - VARIANT_KEYS:
                raise ScenarioError(
                    f'{path}: variant {vname!r}: accepted keys {sorted(VARIANT_KEYS)}'
                )
            if 'nodes' in v and (
                not isinstance(v['nodes'], dict) or set(v['nodes']) - set(NODE_NAMES)
            ):
                raise ScenarioError(
                    f'{path}: variant {vname!r}: nodes must map plant/controller/injector'
                )
            if 'controllers' in v and (
                not isinstance(v['controllers'], list)
                or not v['controllers']
                or not all(resolvable_controller(c, known) for c in v['controllers'])
            ):
                raise ScenarioError(
                    f'{path}: variant {vname!r}: controllers must be a non-empty '
                    f'list of {", ".join(known)}; got {v["controllers"]!r}'
                )
            if 'params_files' in v:
                v['params_files'] = resolve_params_files(path, v['params_files'])
            variants[vname] = v
    if 'fault_schedule_file' in doc:
        f = Path(doc['fault_schedule_file'])
        doc['fault_schedule_file'] = str(f if f.is_absolute() else (path.parent / f).resolve())
    doc['name'] = path.stem
    doc['path'] = str(path)
    doc['text'] = text
    return doc


def resolvable_controller(name, known) -> bool:
    """``name`` is one of ``known`` or a ``module:Class`` that resolves."""
    if name in known:
        return True
    if not isinstance(name, str) or ':' not in name:
        return False
    try:
        registry.resolve(name)
    except registry.ControllerNotFound:
        return False
    return True


def _check_controllers(path, doc: dict) -> list:
    """Check the scenario's ``controller_variants`` and ``controllers`` (ScenarioError, one line
    naming the registered controllers); returns the names a run may take."""
    named = doc.setdefault('controller_variants', {}) or {}
    if not isinstance(named, dict):
        raise ScenarioError(
            f'{path}: controller_variants must map names to {{controller: <registered>, ...}}'
        )
    registered = registry.names()
    for name, over in named.items():
        if name in registered or not isinstance(over, dict) or not over.get('controller'):
            raise ScenarioError(
                f'{path}: controller variant {name!r}: needs a new name and '
                f'controller: one of {", ".join(registered)} (or module:Class), then parameter '
                f'overrides; got {over!r}'
            )
        check_controller(path, over['controller'], registered)
    doc['controller_variants'] = named
    known = list(registered) + list(named)
    bad = [c for c in doc['controllers'] if not resolvable_controller(c, known)]
    if bad:
        raise ScenarioError(
            f'{path}: unknown controller(s) {bad}; accepted: {", ".join(known)} (or module:Class)'
        )
    return known


# ----- the link ---------------------------------------------------------------------------------
def link_defaults() -> dict:
    """Every parameter of the link node with its default, flat as the node declares them (its
    LinkRelaySettings, then one LinkParams per direction under ``imu.`` and ``thrust_cmd.``)."""
    out = dict(defaults(LinkRelaySettings))
    for prefix in LINK_DIRECTIONS:
        out.update({f'{prefix}.{k}': v for k, v in defaults(LinkParams).items()})
    return out


def link_configuration(flat: dict) -> tuple[LinkRelaySettings, dict[str, LinkParams]]:
    """The link node's settings and each direction's LinkParams from flat parameters, checked by
    their own ``validate``; a one-line ParamError naming the parameter (``link: imu.delay_s=...``)
    otherwise, as the node words it."""
    own = defaults(LinkRelaySettings)
    what = LinkRelaySettings.WHAT
    settings = fill_dataclass(LinkRelaySettings, {k: v for k, v in flat.items() if k in own}, what)
    settings.validate()
    directions = {}
    for prefix in LINK_DIRECTIONS:
        mapping = {k.split('.', 1)[1]: v for k, v in flat.items() if k.startswith(f'{prefix}.')}
        try:
            params = fill_dataclass(LinkParams, mapping, LinkParams.WHAT)
            params.validate()
        except ParamError as exc:
            head = f'{LinkParams.WHAT}: '
            raise ParamError(str(exc).replace(head, f'{head}{prefix}.', 1)) from None
        directions[prefix] = params
    return settings, directions


def check_link(path, link) -> dict | None:
    """A scenario's ``link`` (or a ``--link`` file's mapping) as flat link node parameters
    (``imu: {delay_s: 0.005}`` -> ``imu.delay_s``), checked by the node's own dataclasses; None
    without one. A ScenarioError (one line naming the key) otherwise. ``plant_prefix`` stays ''
    in a run: the plant's topics are where the recorder records them, the controller's move."""
    if link is None:
        return None
    if not isinstance(link, dict):
        raise ScenarioError(
            f"{path}: link: must map the link node's parameters (seed, imu: {{delay_s: ...}}, "
            f'thrust_cmd: {{...}}, ...); got {link!r}'
        )
    flat = {}
    for key, value in link.items():
        if key in LINK_DIRECTIONS and isinstance(value, dict):
            flat.update({f'{key}.{k}': v for k, v in value.items()})
        else:
            flat[str(key)] = value
    unknown = sorted(set(flat) - set(link_defaults()))
    if unknown:
        raise ScenarioError(
            f'{path}: link: unknown key(s) {unknown}; accepted: '
            f'{", ".join(defaults(LinkRelaySettings))}, and under '
            f'{" / ".join(LINK_DIRECTIONS)}: {", ".join(defaults(LinkParams))}'
        )
    if flat.get('plant_prefix', '') != '':
        raise ScenarioError(
            f'{path}: link: plant_prefix={flat["plant_prefix"]!r} is invalid in a run; accepted: '
            f"'' (the plant's topics stay where they are; controller_prefix moves the "
            f"controller's)"
        )
    try:
        link_configuration(flat)
    except ParamError as exc:
        raise ScenarioError(f'{path}: {exc}') from None
    return flat


def load_link_file(file) -> dict | None:
    """``run_experiment --link FILE``: a YAML file holding what a scenario's ``link`` key holds
    (checked as :func:`check_link` does)."""
    from quad_ftc_experiment.config.yaml_file import load_yaml

    path = Path(file)
    doc = load_yaml(path, ScenarioError, prefix='--link ')
    return check_link(f'--link {path}', doc if doc is not None else {})


def link_runs(scenario: dict) -> bool:
    """Whether a run of ``scenario`` starts the link node: it has a ``link`` with a direction
    impaired, or ``relay_unimpaired``. Otherwise the link is bypassed: plant and controller talk
    directly, as without a ``link``."""
    flat = scenario.get('link')
    if not flat:
        return False
    settings, directions = link_configuration(flat)
    return settings.relay_unimpaired or any(p.impaired for p in directions.values())


def run_control_qos(scenario: dict) -> str:
    """The reliability of a run's control topics (topics.CONTROL_TOPICS): the scenario's
    ``control_qos``, else its link's, else 'reliable'. Plant, controller and link node all take
    it (a best-effort writer matches no reliable reader). Two different values are a
    ScenarioError."""
    link = scenario.get('link') or {}
    own, linked = scenario.get('control_qos'), link.get('control_qos')
    if own is not None and linked is not None and own != linked:
        raise ScenarioError(
            f'control_qos: the scenario says {own!r} and its link {linked!r}; give one'
        )
    return own or linked or 'reliable'


def link_round_trip_s(flat: dict) -> float:
    """The longest round trip of a sample and its answer over the link [s wall]: each
    direction's delay plus its jitter's largest deviation (a FIFO hold never goes beyond it)."""
    _, directions = link_configuration(flat)
    return sum(
        p.delay_s + JITTER_BOUND[p.jitter_distribution] * p.jitter_s for p in directions.values()
    )


def nested_link_parameters(flat: dict) -> dict:
    """Flat link parameters as a params file nests them (``imu: {delay_s: ...}``)."""
    out: dict = {}
    for key, value in flat.items():
        prefix, _, name = key.partition('.')
        if name and prefix in LINK_DIRECTIONS:
            out.setdefault(prefix, {})[name] = value
        else:
            out[key] = value
    return out


def scenario_variants(scenario: dict) -> list[tuple[str | None, dict]]:
    """``[(variant name, scenario for it)]``; ``[(None, scenario)]`` without variants. A variant's
    ``params_files``, ``seed`` and ``controllers`` replace the scenario's, its ``nodes`` overrides
    are merged per node."""
    variants = scenario.get('variants')
    if not variants:
        return [(None, scenario)]
    out = []
    for name, v in variants.items():
        sc = copy.deepcopy({k: val for k, val in scenario.items() if k != 'variants'})
        if 'params_files' in v:
            sc['params_files'] = copy.deepcopy(v['params_files'])
        if 'seed' in v:
            sc['seed'] = v['seed']
        if 'controllers' in v:
            sc['controllers'] = list(v['controllers'])
            sc['variant_controllers'] = True
        for node, over in (v.get('nodes') or {}).items():
            sc['nodes'][node] = {**(sc['nodes'].get(node) or {}), **(over or {})}
        sc['variant'] = name
        out.append((name, sc))
    return out


def controller_names(scenario: dict) -> list[str]:
    """Every controller name a run of this scenario may take: the registered ones and its
    controller variants (and any ``module:Class``, which :func:`check_controller` accepts)."""
    return list(registry.names()) + list(scenario.get('controller_variants') or {})


def registered_controller(scenario: dict, name: str) -> str:
    """The registered controller (registry name or ``module:Class``) of a run's controller name:
    its controller variant's ``controller``, or the name itself."""
    named = (scenario.get('controller_variants') or {}).get(name)
    return named['controller'] if named else name


def shared_controller_settings(scenario: dict, name: str, values: dict) -> dict:
    """The part of the scenario's shared controller settings ``values`` (profile files, ``nodes``)
    a run of ``name`` takes: the keys its core declares, and those no controller of the scenario
    declares (the node refuses them by name); see the module docstring."""
    own = set(node_defaults('controller', registered_controller(scenario, name)))
    if set(values) <= own:
        return dict(values)
    others: set = set()
    for other in {*scenario.get('controllers', ()), *(scenario.get('controller_variants') or {})}:
        others |= set(node_defaults('controller', registered_controller(scenario, other)))
    return {k: v for k, v in values.items() if k in own or k not in others}


def variant_controllers(sc: dict, controllers: list[str], from_command_line: bool) -> list[str]:
    """Controllers to run on one variant: its own ``controllers`` if it has them (narrowed to those
    asked for with ``--controller``), else the run's list (``--controller``'s, or the
    scenario's)."""
    if not sc.get('variant_controllers'):
        return list(controllers)
    return [c for c in sc['controllers'] if not from_command_line or c in controllers]


# ----- parameters -------------------------------------------------------------------------------
def profile_parameters(scenario: dict, node: str) -> dict:
    """What the node's profile files (``params_files``, in order) set for it."""
    out: dict = {}
    for f in scenario.get('params_files', {}).get(node, []):
        try:
            doc = yaml.safe_load(Path(f).read_text()) or {}
        except (OSError, yaml.YAMLError) as exc:
            raise ScenarioError(f'params file {f}: {exc}') from None
        out.update(params_for_node(doc, node))
    return out


def run_overrides(
    scenario: dict, controller: str, realtime: bool, recording: bool, profiles: dict
) -> dict:
    """``{node: overrides}`` of one run: the scenario's ``nodes`` (for the controller, the shared
    settings its core takes), the named controller's overrides (a ``controller_variants`` entry),
    and what the launcher sets.

    * plant ``clock_every``: ``/clock`` at about ``CLOCK_RATE`` (100 Hz), not every control step,
      unless the scenario sets it. Nothing needs it faster (control, the bag's analysis and the
      equivalence use the header stamps; the injector's 50 Hz truth timer and the 1 Hz diagnostics
      fire on it), and every sim-time node wakes up for each tick.
    * a controller that takes the true lambda (the oracle), in lockstep: ``true_lambda_stamped``
      (unless the scenario sets it), and with it ``/clock`` at every control step and the
      injector's ``fault/lambda`` at the control rate from t = 0, so that each sample gets the
      lambda in force at its stamp (quad_ftc_control.supervisor.TrueLambdaFeed): the same flight
      in every run, and the headless loop's.
    * a link (:func:`link_runs`): plant ``lockstep_resend_s`` = the link's longest round trip
      plus ``LINK_RESEND_MARGIN_S`` (unless the scenario or a profile sets it): a lost sample or
      command costs that much wall time instead of the default half second.
    * ``control_qos`` (:func:`run_control_qos`) other than reliable: the plant's and the
      controller's ``control_qos``.
    * real time: the plant applies each command one control period after the sample it answers, so
      a controller with an observer regressor (``observer_regressor``) gets ``observer_regressor:
      actuator_model`` and one more ``actuator_delay_steps`` than its profile has, unless the
      scenario sets ``observer_regressor`` itself.
    """
    nodes = scenario['nodes']

    def value(node, name, default):
        over = nodes.get(node) or {}
        return over[name] if name in over else profiles[node].get(name, default)

    plant = dict(nodes.get('plant') or {})
    plant['duration'] = float(scenario['duration'])
    plant['seed'] = int(scenario['seed'])
    plant['time_mode'] = 'realtime' if realtime else 'lockstep'
    plant['min_imu_subscribers'] = 2 if recording else 1
    plant.setdefault('startup_timeout_s', float(scenario['startup_timeout']))
    if 'clock_every' not in plant:
        rate = float(value('plant', 'control_rate', node_defaults('plant')['control_rate']))
        plant['clock_every'] = max(1, int(round(rate / CLOCK_RATE)))
    if link_runs(scenario) and 'lockstep_resend_s' not in {**profiles['plant'], **plant}:
        resend_s = link_round_trip_s(scenario['link']) + LINK_RESEND_MARGIN_S
        plant['lockstep_resend_s'] = round(resend_s, 6)
    control_qos = run_control_qos(scenario)
    if control_qos != 'reliable':  # (reliable, the default: no key, the parameters are today's)
        plant['control_qos'] = control_qos
    named = dict((scenario.get('controller_variants') or {}).get(controller) or {})
    shared = shared_controller_settings(scenario, controller, nodes.get('controller') or {})
    ctl = {**shared, **named}
    ctl['controller'] = registered_controller(scenario, controller)
    if control_qos != 'reliable':
        ctl['control_qos'] = control_qos
    declared = node_defaults('controller', ctl['controller'])
    if realtime and 'observer_regressor' in declared and 'observer_regressor' not in ctl:
        ctl['observer_regressor'] = 'actuator_model'
        ctl['actuator_delay_steps'] = int(value('controller', 'actuator_delay_steps', 0)) + 1
    inj = dict(nodes.get('injector') or {})
    if not realtime and registry.resolve(ctl['controller']).takes_true_lambda:
        ctl.setdefault('true_lambda_stamped', True)
    if ctl.get('true_lambda_stamped'):  # its samples wait for fault/lambda of their stamp
        rate = float(value('plant', 'control_rate', node_defaults('plant')['control_rate']))
        plant['clock_every'] = 1
        inj['publish_rate'] = rate
        inj['publish_at_start'] = True
    if 'fault_schedule' in scenario:
        inj['schedule_yaml'] = yaml.safe_dump(scenario['fault_schedule'], sort_keys=False)
    elif 'fault_schedule_file' in scenario:
        inj['schedule_file'] = scenario['fault_schedule_file']
    return {'injector': inj, 'controller': ctl, 'plant': plant}


def effective_parameters(
    scenario: dict,
    controller: str,
    realtime: bool = False,
    recording: bool = True,
    extra: dict | None = None,
) -> dict:
    """``{node: every parameter it declares}`` for one run (defaults, then profiles, then
    overrides, then ``extra``: ``{node: {...}}`` the launcher adds, e.g. the plant's status
    file); with a link that runs (:func:`link_runs`) ``link`` too, the link node's parameters
    (flat: ``imu.delay_s``, ...).

    A key no parameter class declares is kept: the node rejects it by name at start-up.
    """
    profiles = {n: profile_parameters(scenario, n) for n in NODE_NAMES}
    profiles['controller'] = shared_controller_settings(
        scenario, controller, profiles['controller']
    )
    over = run_overrides(scenario, controller, realtime, recording, profiles)
    registered = over['controller']['controller']
    out = {}
    for n in NODE_NAMES:
        base = node_defaults(n, registered if n == 'controller' else None)
        out[n] = {**base, **profiles[n], **over[n], **((extra or {}).get(n) or {})}
    if link_runs(scenario):
        out['link'] = {**link_defaults(), **scenario['link'], **((extra or {}).get('link') or {})}
        out['link']['control_qos'] = run_control_qos(scenario)
    return out


def core_parameters(params: dict):
    """``(PlantParams, core params, FaultSchedule)`` from effective parameters (as stored in a bag
    or returned by :func:`effective_parameters`), for a headless flight of the same run; the core
    params are the dataclass of the run's registered controller (ControllerParams for iifc and
    smc). :func:`controller_core` builds the core."""
    from quad_ftc_fault.faults import FaultSchedule
    from quad_ftc_sim.plant import PlantParams

    def pick(cls, node):
        names = set(defaults(cls))
        return cls.from_mapping({k: v for k, v in params[node].items() if k in names})

    inj = params['injector']
    if inj.get('schedule_yaml', '').strip():
        schedule = FaultSchedule.from_yaml_text(inj['schedule_yaml'])
    elif inj.get('schedule_file'):
        schedule = FaultSchedule.from_file(inj['schedule_file'])
    else:
        default = paths.share('quad_ftc_fault') / 'config' / 'eq63_schedule.yaml'
        schedule = FaultSchedule.from_file(str(default))
    _, core_params, _ = registry.split_node_parameters(params['controller'])
    return pick(PlantParams, 'plant'), core_params, schedule


def controller_core(params: dict):
    """A new controller core of effective parameters ``params`` (the run's registered controller
    with its parameters), as the controller node builds it."""
    registration, core_params, _ = registry.split_node_parameters(params['controller'])
    return registration.build(core_params)


def write_params_file(path: Path, node_name: str, params: dict) -> Path:
    """A ROS params file ``{node_name: {ros__parameters: params}}``."""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(yaml.safe_dump({node_name: {'ros__parameters': params}}, sort_keys=False))
    return path


__all__ = [
    'NODES',
    'NODE_NAMES',
    'ScenarioError',
    'load_scenario',
    'scenario_variants',
    'variant_controllers',
    'effective_parameters',
    'run_control_qos',
    'core_parameters',
    'controller_core',
    'registered_controller',
    'resolvable_controller',
    'controller_names',
    'write_params_file',
    'check_link',
    'load_link_file',
    'link_runs',
    'nested_link_parameters',
    'node_defaults',
    'parameter_classes',
    'as_mapping',
    'fill_dataclass',
]
