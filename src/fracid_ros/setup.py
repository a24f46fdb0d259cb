from glob import glob

from setuptools import find_packages
from setuptools import setup

package_name = 'fracid_ros'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml')),
        ('share/' + package_name + '/launch', glob('launch/*.launch.py')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='fracid team',
    maintainer_email='team@fracid.dev',
    description=('Single-run relay identification of fractional-order TITO models with Haar wavelet '
                 'operational matrices: numerical core, recorder, identifier and offline tools.'),
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'fracid = fracid_ros.cli:main',
            'recorder = fracid_ros.executables:recorder',
            'identifier = fracid_ros.executables:identifier',
            'tuner = fracid_ros.executables:tuner',
        ],
    },
)
