"""ament_python packaging of quad_ftc_experiment: executables to lib/quad_ftc_experiment (ros2
run), the benchmark's C floor program to share/quad_ftc_experiment."""

from glob import glob
import os

from setuptools import find_packages, setup

package_name = 'quad_ftc_experiment'
# --symlink-install runs this in build/<pkg>, where a deleted source file leaves a dangling symlink
# that glob still matches: keep only files that exist. colcon runs this file from build/<pkg> (a
# symlink there): find the subpackages in the source tree.
SOURCE_DIR = os.path.dirname(os.path.realpath(__file__))
bench_files = sorted(f for f in glob(os.path.join('bench', '*')) if os.path.exists(f))

setup(
    name=package_name,
    version='0.2.0',
    packages=find_packages(where=SOURCE_DIR, exclude=['test', 'test.*']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        (os.path.join('share', package_name, 'bench'), bench_files),
    ],
    install_requires=['setuptools'],
    # colcon test runs pytest when a package names it as its test dependency
    extras_require={'test': ['pytest']},
    zip_safe=True,
    maintainer='quad-ftc-hils developers',
    maintainer_email='dev@quad-ftc-hils.org',
    description='Launcher, recorder, bag I/O, replay, metrics, reports and benchmarks of the '
    'quad-ftc-hils rig.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'run_experiment = quad_ftc_experiment.runner.launcher:main',
            'recorder = quad_ftc_experiment.nodes.recorder:main',
            'replay = quad_ftc_experiment.analysis.replay:main',
            'analyze = quad_ftc_experiment.analysis.report:main',
            'bench = quad_ftc_experiment.bench.benchmark:main',
            'sweep = quad_ftc_experiment.sweep.engine:main',
            'sensitivity = quad_ftc_experiment.sweep.sensitivity:main',
            'compare = quad_ftc_experiment.analysis.compare:main',
            'conform = quad_ftc_experiment.conform.kit:main',
            'link_node = quad_ftc_experiment.nodes.link:main',
            'calibrate = quad_ftc_experiment.calibrate.command:main',
        ],
    },
)
