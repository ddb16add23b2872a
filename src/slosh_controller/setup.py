from glob import glob

from setuptools import find_packages, setup

package_name = 'slosh_controller'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    package_data={package_name: ['controllers/*.json']},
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
    description=('Slosh estimator, slosh controller (mu / fixed-order / first files), '
                 'stroke loop and sequencer nodes'),
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'slosh_estimator = slosh_controller.estimator_node:main',
            'slosh_controller = slosh_controller.controller_node:main',
            'stroke_loop = slosh_controller.stroke_loop_node:main',
            'sequencer = slosh_controller.sequencer_node:main',
        ],
    },
)
