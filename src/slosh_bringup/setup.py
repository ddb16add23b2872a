from glob import glob

from setuptools import setup

package_name = 'slosh_bringup'

setup(
    name=package_name,
    version='0.1.0',
    packages=[],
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
    description=('Bring-up of the slosh bench: the node graph, its launch file and the shared, '
                 'rig and simulation parameter files'),
    license='Apache-2.0',
    entry_points={
        'console_scripts': [],
    },
)
