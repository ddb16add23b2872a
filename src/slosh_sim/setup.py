from glob import glob

from setuptools import find_packages, setup

package_name = 'slosh_sim'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    package_data={package_name: ['data/*.yaml']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml')),
        ('share/' + package_name + '/launch', glob('launch/*.py')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='Slosh bench team',
    maintainer_email='bench@slosh-bench.org',
    description=('Simulated slosh rig: hexapod drive, tank and fluid models, load cells, at the '
                 'wire'),
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'rig_sim = slosh_sim.rig_sim_node:main',
        ],
    },
)
