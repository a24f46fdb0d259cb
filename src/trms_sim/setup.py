from glob import glob

from setuptools import find_packages
from setuptools import setup

package_name = 'trms_sim'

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
    description=('Twin rotor MIMO system and linear TITO plant simulator (delays, fractional elements, '
                 'measurement noise).'),
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'trms_sim = trms_sim.executables:trms_sim',
        ],
    },
)
