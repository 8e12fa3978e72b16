<?xml version="1.0" encoding="utf-8"?>
<!-- A glass ball with Mitsuba's default indices (int_ior "bk7", ext_ior "air") in front of emitting
     spheres, under a constant sky: Fresnel reflection and refraction, a Monte Carlo scene. -->
<scene version="3.0.0">
    <default name="spp" value="1"/>

    <integrator type="path">
        <integer name="max_depth" value="6"/>
    </integrator>

    <sensor type="perspective">
        <float name="fov" value="40"/>
        <float name="near_clip" value="1"/>
        <transform name="to_world">
            <lookat origin="0, 0.6, 5" target="0, 0.2, 0" up="0, 1, 0"/>
        </transform>
        <sampler type="multijitter">
            <integer name="sample_count" value="$spp"/>
            <boolean name="jitter" value="false"/>
        </sampler>
        <film type="hdrfilm">
            <integer name="width" value="64"/>
            <integer name="height" value="48"/>
            <rfilter type="box"/>
        </film>
    </sensor>

    <shape type="sphere">
        <point name="center" x="0" y="0.2" z="0"/>
        <float name="radius" value="1"/>
        <bsdf type="dielectric"/>
    </shape>
    <shape type="sphere">
        <point name="center" x="-1.2" y="0.6" z="-3"/>
        <float name="radius" value="1"/>
        <bsdf type="diffuse"><rgb name="reflectance" value="0"/></bsdf>
        <emitter type="area"><rgb name="radiance" value="0.9, 0.15, 0.1"/></emitter>
    </shape>
    <shape type="sphere">
        <point name="center" x="1.4" y="-0.2" z="-2.5"/>
        <float name="radius" value="0.9"/>
        <bsdf type="diffuse"><rgb name="reflectance" value="0"/></bsdf>
        <emitter type="area"><rgb name="radiance" value="0.1, 0.3, 0.9"/></emitter>
    </shape>

    <emitter type="constant">
        <rgb name="radiance" value="0.15, 0.18, 0.25"/>
    </emitter>
</scene>
