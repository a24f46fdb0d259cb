from glob import glob

from setuptools import find_packages
from setuptools import setup

package_name = 'relay_pid'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='fracid team',
    maintainer_email='team@fracid.dev',
    description=('Two decentralised PID loops with a relay switched in parallel by a service call, '
                 'for the single-run relay experiment.'),
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'relay_pid = relay_pid.executables:relay_pid',
        ],
    },
)
